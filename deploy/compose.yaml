# The full stack: metadata in PostgreSQL 15, tile blobs in MinIO (S3), two hdmapd replicas and
# hdmap-worker processes sharing one store (docs/deploy.md). The one-service embedded store is
# deploy/compose.single.yaml.
#   bash deploy/make-secrets.sh          # random secrets into deploy/secrets/ (once)
#   docker compose -f deploy/compose.yaml up -d --scale hdmap-worker=4
# hdmapd-a and hdmapd-b listen on 127.0.0.1:50051 and :50052 only (put a gRPC load balancer or
# TLS in front to serve other hosts). Secrets are files under /run/secrets, never environment
# values or config keys, never logged. Validate without an engine: deploy/validate-compose.sh.

x-hdmap: &hdmap
  image: hdmap/hdmapd:0.1.0
  volumes:
    - hdmap-data:/var/lib/hdmap                       # drive logs and uploads (shared)
    - ./hdmap.fleet.yaml:/etc/hdmap/hdmap.yaml:ro
  secrets: [db_url, s3_secret, tokens]
  depends_on:
    postgres:
      condition: service_healthy
    bucket:
      condition: service_completed_successfully
  stop_signal: SIGTERM
  restart: unless-stopped

x-hdmapd-health: &hdmapd-health
  test: ["CMD", "/usr/local/bin/hdmapd", "--health-check", "127.0.0.1:50051"]
  interval: 10s
  timeout: 5s
  retries: 3
  start_period: 10s

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: hdmap
      POSTGRES_DB: hdmap
      POSTGRES_PASSWORD_FILE: /run/secrets/db_password
    secrets: [db_password]
    volumes:
      - hdmap-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "hdmap", "-d", "hdmap"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  minio:
    image: minio/minio:RELEASE.2024-06-13T22-53-53Z
    command: ["server", "/data"]
    environment:
      MINIO_ROOT_USER: hdmap
      MINIO_ROOT_PASSWORD_FILE: /run/secrets/s3_secret
    secrets: [s3_secret]
    volumes:
      - hdmap-s3:/data
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:9000/minio/health/live"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  bucket:                                             # one-shot: creates the tile bucket
    image: minio/mc:RELEASE.2024-06-12T14-34-03Z
    entrypoint: ["/bin/sh", "-c"]
    command:
      - mc alias set local http://minio:9000 hdmap "$$(cat /run/secrets/s3_secret)" >/dev/null &&
        mc mb --ignore-existing local/hdmap-tiles
    secrets: [s3_secret]
    depends_on:
      minio:
        condition: service_healthy
    restart: "no"

  hdmapd-a:
    <<: *hdmap
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      target: runtime
    ports:
      - "127.0.0.1:50051:50051"
    healthcheck: *hdmapd-health
    stop_grace_period: 30s

  hdmapd-b:
    <<: *hdmap
    ports:
      - "127.0.0.1:50052:50051"
    healthcheck: *hdmapd-health
    stop_grace_period: 30s

  hdmap-worker:
    <<: *hdmap
    entrypoint: ["/usr/local/bin/hdmap-worker", "--config", "/etc/hdmap/hdmap.yaml"]
    deploy:
      replicas: 2
    healthcheck:
      disable: true                                   # a worker serves no port
    stop_grace_period: 60s                            # drains: its job goes back to the queue

secrets:
  db_password:
    file: ./secrets/db_password
  db_url:
    file: ./secrets/db_url
  s3_secret:
    file: ./secrets/s3_secret
  tokens:
    file: ./secrets/tokens.yaml

volumes:
  hdmap-data:
  hdmap-pg:
  hdmap-s3:
