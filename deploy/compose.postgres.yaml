# The fleet shape of deploy/compose.yaml: metadata in PostgreSQL 15, so hdmapd replicas and any
# number of hdmap-worker processes share one store (docs/storage.md "PostgreSQL"). Blobs, logs
# and uploads stay on the shared volume until the S3 backend lands (issue 21).
#   HDMAP_DB_PASSWORD=... docker compose -f compose.yaml -f compose.postgres.yaml up --scale hdmap-worker=3
# The password reaches hdmapd and hdmap-worker only in HDMAP_DATABASE_URL (never in a config file,
# never logged). Validate without an engine: deploy/validate-compose.sh.
version: "3.8"

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: hdmap
      POSTGRES_DB: hdmap
      POSTGRES_PASSWORD: ${HDMAP_DB_PASSWORD:?set HDMAP_DB_PASSWORD}
    volumes:
      - hdmap-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "hdmap", "-d", "hdmap"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  hdmapd:
    environment:
      HDMAP_DATABASE_URL: postgresql://hdmap:${HDMAP_DB_PASSWORD:?set HDMAP_DB_PASSWORD}@postgres:5432/hdmap
    depends_on:
      postgres:
        condition: service_healthy

  hdmap-worker:
    environment:
      HDMAP_DATABASE_URL: postgresql://hdmap:${HDMAP_DB_PASSWORD:?set HDMAP_DB_PASSWORD}@postgres:5432/hdmap

volumes:
  hdmap-pg:
