# hdmapd configuration (every key, with its default unless noted). Strict: an unknown key or an
# out-of-range value stops start-up with a message naming the key. Flags override the file:
#   hdmapd --config /etc/hdmap/hdmap.yaml [--listen HOST:PORT] [--data-dir DIR] [--tokens FILE]
# Relative paths are resolved against this file's directory. Units are in the key names.
server:
  listen: "0.0.0.0:50051"        # host:port (port 0: any free port)
  worker_threads: 8              # threads for blocking storage work [1, 256]
  shutdown_grace_ms: 10000       # SIGTERM: in-flight calls get this long [0, 600000]
  log_level: info                # trace | debug | info | warn | error | off
  tile_cache_bytes: 268435456    # LRU of served tile blobs [0 (off), 68719476736]
  health_probe_ms: 5000          # health is NOT_SERVING while a store read fails; probed this often [100, 600000]

storage:
  backend: embedded              # embedded: SQLite (WAL) in root | postgres: PostgreSQL (a fleet)
  root: /var/lib/hdmap           # SQLite (embedded), blob files (no s3.bucket), logs and uploads
  fsync: true                    # false only for throwaway stores
  busy_timeout_ms: 5000          # [1, 600000]
  # backend: postgres (any number of hdmapd replicas and hdmap-worker processes) needs the DSN:
  # database_url: "postgresql://hdmap@db:5432/hdmap", or database_url_file (a mounted secret),
  # or the environment variable HDMAP_DATABASE_URL. Refused with backend: embedded.
  database_url: ""
  database_connections: 8        # PostgreSQL sessions per process [1, 256]
  orphan_blob_grace_s: 86400     # unnamed tile blobs (failed commits) deleted once this old; 0: never
  blob_sweep_interval_s: 3600    # checked this often [60, 604800]
  s3:                            # tile blobs in an S3-compatible bucket; empty bucket: files in root
    endpoint: ""                 # "https://s3.eu-central-1.amazonaws.com", "http://minio:9000"
    region: us-east-1            # SigV4 signing region
    bucket: ""
    prefix: ""                   # key prefix, e.g. "hdmap/": objects <prefix>blobs/ab/cdef...
    path_style: true             # endpoint/bucket/key (false: bucket.host/key)
    create_bucket: false         # create the bucket at start-up when missing
    access_key: ""               # or the environment variable AWS_ACCESS_KEY_ID
    secret_key_file: ""          # a file holding the secret, or AWS_SECRET_ACCESS_KEY
    timeout_ms: 30000            # per request [100, 600000]

auth:
  enabled: true                  # false: every caller is admin (development only)
  tokens_file: /etc/hdmap/tokens.yaml   # hashed API tokens (docs/api.md "Roles and tokens")

tls:                             # both or neither; empty: plaintext gRPC
  cert_file: ""                  # PEM certificate chain
  key_file: ""                   # PEM private key

limits:
  max_message_bytes: 16777216    # gRPC message size [65536, 1073741824]
  max_chunk_bytes: 8388608       # UploadChunk.data [1024, max_message_bytes - 4096]
  max_points_per_frame: 4000000  # points in one drive-log frame [1, 100000000]
  max_frame_bytes: 67108864      # one drive-log chunk [1024, 2147483647]
  max_upload_bytes: 68719476736  # one drive log [1024, 17592186044416]
  max_import_bytes: 4294967296   # one base-map import [1048576, 274877906944]
  max_list_tiles: 100000         # tiles per ListTiles answer [1, 10000000]
  min_timestamp_ns: 631152000000000000    # 1990-01-01: earlier timestamps are absurd
  max_timestamp_ns: 4102444800000000000   # 2100-01-01: later timestamps are absurd

uploads:
  expire_after_s: 86400          # open uploads untouched this long are deleted [1, 31536000]
  sweep_interval_s: 60           # expiry runs this often [1, 86400]
  checkpoint_interval_bytes: 67108864   # validation checkpoint spacing [1048576, 17179869184]

watch:
  poll_interval_ms: 200          # WatchJob / WatchTiles poll the store this often [10, 60000]

metrics:
  listen: ""                     # Prometheus GET /metrics on host:port ("" = off); no token: keep it internal
http:                            # the review page and its JSON API (docs/review.md); tokens and roles as gRPC
  listen: ""                     # host:port ("" = off), HTTPS with the tls section's certificate
  session_max_age_s: 43200       # the sign-in cookie's lifetime [60, 2592000]
  raster_cache_bytes: 67108864   # rendered tile rasters kept in memory [0, 17179869184]
workers:                         # job workers (workers/: register, dynamic, change, publish)
  threads: 1                     # hdmapd's in-process workers [0 (none: hdmap-worker processes), 64]
  concurrency: 1                 # jobs one hdmap-worker process runs at once [1, 64] (hdmapd ignores it)
  pipeline_threads: 0            # TBB threads per job (0 = all cores) [0, 256]
  lease_ms: 120000               # a job's lease without heartbeat [1000, 86400000]
  heartbeat_ms: 2000             # a running job's heartbeat at most this often [100, lease_ms / 2]
  tile_cache_bytes: 536870912    # decoded map tiles per job [1048576, 1099511627776]
  score_truth_labels: false      # score dynamic removal against simulator truth labels (evaluation only)
  # pipeline:                    # the drive-log pipeline's settings; every key, default and range:
  #   registration:              #   `hdmapd --describe-pipeline` and docs/workers.md, "Settings"
  #     max_correction_m: 3
  #   change:
  #     max_range_m: 80
