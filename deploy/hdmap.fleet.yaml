# hdmapd and hdmap-worker in the fleet stack (deploy/compose.yaml): metadata in PostgreSQL, tile
# blobs in MinIO (S3), drive logs and uploads on the shared volume. Secrets are files the stack
# mounts under /run/secrets (deploy/make-secrets.sh writes them). Every other key keeps its
# default (deploy/hdmap.example.yaml lists them all).
server:
  listen: 0.0.0.0:50051
storage:
  backend: postgres
  root: /var/lib/hdmap
  database_url_file: /run/secrets/db_url
  s3:
    endpoint: http://minio:9000
    bucket: hdmap-tiles
    access_key: hdmap
    secret_key_file: /run/secrets/s3_secret
auth:
  enabled: true
  tokens_file: /run/secrets/tokens
workers:
  threads: 0                     # jobs run in the hdmap-worker services
