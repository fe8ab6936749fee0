# hdmapd with a persistent volume for its embedded store, the example config and a health check on
# grpc.health.v1. Validate without an engine: docker-compose -f deploy/compose.yaml config -q
# Tokens: put the hashed tokens file (docs/api.md "Roles and tokens") at deploy/tokens.yaml
# (`echo -n "$TOKEN" | hdmapd --hash-token` prints a hash).
version: "3.8"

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

volumes:
  hdmap-data:
