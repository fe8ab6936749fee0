# hdmapd with a persistent volume for its embedded store, the example config and a health check on
# grpc.health.v1, and hdmap-worker processes over the same store (one host: the embedded store is
# SQLite on a shared volume; `docker compose up --scale hdmap-worker=3` for more). hdmapd's own
# in-process worker (workers.threads) leases from the same queue. Validate without an engine:
# docker-compose -f deploy/compose.single.yaml config -q (deploy/compose.yaml is the fleet stack)
# Tokens: put the hashed tokens file (docs/api.md "Roles and tokens") at deploy/tokens.yaml
# (`echo -n "$TOKEN" | hdmapd --hash-token` prints a hash).

services:
  hdmapd:
    build:
      context: ..
      dockerfile: deploy/Dockerfile
      target: runtime
    image: hdmap/hdmapd:0.1.0
    command: ["--listen", "0.0.0.0:50051"]
    ports:
      - "50051:50051"
    volumes:
      - hdmap-data:/var/lib/hdmap
      - ./hdmap.example.yaml:/etc/hdmap/hdmap.yaml:ro
      - ./tokens.yaml:/etc/hdmap/tokens.yaml:ro
    healthcheck:
      test: ["CMD", "/usr/local/bin/hdmapd", "--health-check", "127.0.0.1:50051"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped

  hdmap-worker:
    image: hdmap/hdmapd:0.1.0
    entrypoint: ["/usr/local/bin/hdmap-worker", "--config", "/etc/hdmap/hdmap.yaml"]
    volumes:
      - hdmap-data:/var/lib/hdmap
      - ./hdmap.example.yaml:/etc/hdmap/hdmap.yaml:ro
    depends_on:
      hdmapd:
        condition: service_healthy
    healthcheck:
      disable: true                  # the image's check is hdmapd's (a worker serves no port)
    stop_signal: SIGTERM             # drains: the running job is released to the queue, exit 0
    stop_grace_period: 60s
    restart: unless-stopped

volumes:
  hdmap-data:
