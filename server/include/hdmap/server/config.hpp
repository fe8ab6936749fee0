/// @file config.hpp
/// @brief `ServerConfig`: everything hdmapd (and, through its `storage` and `workers` sections,
/// hdmap-worker) can be told, with documented defaults and units, and the one strict YAML loader
/// (deploy/hdmap.example.yaml shows every key).
///
/// Strictness: an unknown key, a duplicate key, a value of the wrong kind or an out-of-range value
/// fails with INVALID_ARGUMENT naming the key (`limits.max_message_bytes: 12 is out of range
/// [65536, 1073741824]`). Relative paths (storage.root, auth.tokens_file, tls.*) are resolved
/// against the directory of the config file. Command-line flags override the file (hdmapd), then
/// ValidateServerConfig checks the result again.
///
/// @code
///   HDMAP_ASSIGN_OR_RETURN(ServerConfig config, LoadServerConfig("/etc/hdmap/hdmap.yaml"));
///   config.listen_address = "127.0.0.1:0";   // a flag
///   HDMAP_RETURN_IF_ERROR(ValidateServerConfig(config));
/// @endcode
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"
#include "hdmap/workers/pipeline.hpp"
#include "hdmap/workers/worker.hpp"

namespace hdmap::server {

/// `storage.s3`: tile blobs in an S3-compatible bucket, the store's own settings
/// (storage::S3Config: endpoint, region, bucket, prefix, path_style, create_bucket, access_key,
/// timeout_ms are YAML keys) plus where the secret is. The secret never sits in this file:
/// `secret_key_file` (a mounted secret), else the environment variable AWS_SECRET_ACCESS_KEY;
/// `access_key` else AWS_ACCESS_KEY_ID (resolved by MakeStoreConfig).
struct S3StorageConfig : storage::S3Config {
  std::string secret_key_file;
};

/// Where the metadata lives: SQLite in `storage.root` (one machine), or PostgreSQL (a fleet:
/// any number of hdmapd replicas and hdmap-worker processes on one database).
enum class StorageBackend { kEmbedded, kPostgres };

struct StorageConfig {
  /// `storage.backend`: "embedded" (default) or "postgres". Tile blobs go to S3 with either when
  /// `s3.bucket` is set.
  StorageBackend backend = StorageBackend::kEmbedded;
  /// Directory of the embedded store (SQLite + blobs + logs + uploads). Empty: no storage; the
  /// server then answers only GetServerInfo and health (every other RPC: FAILED_PRECONDITION).
  std::string root;
  bool fsync = true;               ///< false only for throwaway test/bench stores
  int64_t busy_timeout_ms = 5000;  ///< SQLite busy timeout, [1, 600000]
  /// The PostgreSQL database of `backend: postgres` (storage::EmbeddedStoreConfig::database_url):
  /// a libpq URI or connection string (the DSN). Or `database_url_file`: a file holding it (a
  /// mounted secret; surrounding whitespace ignored). Neither given: the environment variable
  /// HDMAP_DATABASE_URL. Required with `backend: postgres`, refused with `embedded`. Never logged.
  std::string database_url;
  std::string database_url_file;
  int database_connections = 8;  ///< PostgreSQL sessions per process, [1, 256]
  /// Tile blobs no tile version names (left by commits that failed between their blobs and
  /// their rows) are deleted once this old (TileStore::SweepOrphanBlobs), checked every
  /// `blob_sweep_interval_s`. 0: never swept. [0, 31536000]; longer than any commit takes.
  int64_t orphan_blob_grace_s = 86400;
  int64_t blob_sweep_interval_s = 3600;  ///< [60, 604800]
  S3StorageConfig s3;
};

struct AuthConfig {
  /// false: every call is accepted as the admin "anonymous" (development only; logged loudly).
  bool enabled = true;
  /// YAML file of hashed tokens (docs/api.md "Roles and tokens"). Required when enabled and a
  /// store is configured.
  std::string tokens_file;
};

struct TlsConfig {
  std::string cert_file;  ///< PEM certificate chain; with key_file enables TLS (both or neither)
  std::string key_file;   ///< PEM private key
};

struct LimitsConfig {
  uint64_t max_message_bytes = 16ull << 20;                ///< gRPC message size limit, [64 KiB, 1 GiB]
  uint64_t max_chunk_bytes = 8ull << 20;                   ///< UploadChunk.data, [1 KiB, max_message_bytes - 4 KiB]
  uint64_t max_points_per_frame = 4000000;                 ///< points in one drive-log frame, [1, 100000000]
  uint64_t max_frame_bytes = 64ull << 20;                  ///< one drive-log chunk (a frame), [1 KiB, 2 GiB - 1]
  uint64_t max_upload_bytes = 64ull << 30;                 ///< one drive log, [1 KiB, 16 TiB]
  uint64_t max_import_bytes = 4ull << 30;                  ///< one base-map import (exact + compact), [1 MiB, 256 GiB]
  uint32_t max_list_tiles = 100000;                        ///< tiles per ListTiles answer, [1, 10000000]
  int64_t min_timestamp_ns = 631152000LL * 1000000000LL;   ///< 1990-01-01: older is absurd
  int64_t max_timestamp_ns = 4102444800LL * 1000000000LL;  ///< 2100-01-01: later is absurd
};

struct UploadsConfig {
  int64_t expire_after_s = 86400;  ///< open uploads untouched this long are deleted, [1, 31536000]
  int64_t sweep_interval_s = 60;   ///< how often expiry runs, [1, 86400]
  /// Validation checkpoints of open uploads are written at least every this many bytes (and when
  /// a stream ends), so a restarted server resumes close to the durable offset. [1 MiB, 16 GiB]
  uint64_t checkpoint_interval_bytes = 64ull << 20;
};

struct WatchConfig {
  int64_t poll_interval_ms = 200;  ///< WatchJob / WatchTiles poll the store this often, [10, 60000]
};

/// In-process workers (workers/): each leases jobs from the store's queue and runs the pipeline.
struct WorkersConfig {
  int threads = 1;                           ///< hdmapd's in-process workers, [0 (none: hdmap-worker processes), 64]
  int concurrency = 1;                       ///< jobs one hdmap-worker process runs at once, [1, 64]
  int64_t heartbeat_ms = 2000;               ///< a running job's heartbeat at most this often, [100, lease_ms / 2]
  int pipeline_threads = 0;                  ///< TBB threads per job for NDT, rays, change (0 = all cores), [0, 256]
  int64_t lease_ms = 120000;                 ///< a job's lease without heartbeat, [1000, 86400000]
  uint64_t tile_cache_bytes = 512ull << 20;  ///< decoded map tiles per job, [1 MiB, 1 TiB]
  /// Score the dynamic filter against the logs' per-point truth labels (simulator logs) into each
  /// job's summary (workers::TruthLabelScorer): for the demo and evaluations, off in production.
  bool score_truth_labels = false;
  /// The drive-log pipeline's settings (`workers.pipeline`: sections registration, ndt, dynamic,
  /// change, cluster, ledger; every key, default and range in workers/pipeline_settings.hpp and
  /// docs/workers.md). num_threads and tile_cache_bytes come from the fields above.
  workers::PipelineConfig pipeline;
};

/// `metrics`: the Prometheus endpoint (GET /metrics, text format; docs/operations.md).
struct MetricsConfig {
  /// host:port of its HTTP listener ("" = off, the default; port 0 picks one). It takes no token:
  /// bind it where only the monitoring network reaches.
  std::string listen;
};

/// `http`: the map engineer's review page and its JSON API (docs/review.md), on its own port.
struct HttpConfig {
  /// host:port of its HTTP listener ("" = off, the default; port 0 picks one). Behind the same
  /// tokens and roles as the gRPC port; HTTPS with tls.cert_file/key_file when TLS is configured.
  std::string listen;
  int64_t session_max_age_s = 43200;          ///< the login cookie's lifetime (s), [60, 2592000]
  uint64_t raster_cache_bytes = 64ull << 20;  ///< LRU of rendered tile rasters (PNG), [0 (off), 16 GiB]
};

struct ServerConfig {
  std::string listen_address = "127.0.0.1:50051";  ///< host:port; port 0 picks a free port
  int worker_threads = 8;                          ///< threads for blocking storage work, [1, 256]
  int64_t shutdown_grace_ms = 10000;               ///< SIGTERM: in-flight calls get this long, [0, 600000]
  std::string log_level = "info";                  ///< trace, debug, info, warn, error, off
  uint64_t tile_cache_bytes = 256ull << 20;        ///< LRU of served tile blobs, [0 (off), 64 GiB]
  /// The health service reads the store this often and reports NOT_SERVING while it cannot,
  /// [100, 600000].
  int64_t health_probe_ms = 5000;
  StorageConfig storage;
  AuthConfig auth;
  TlsConfig tls;
  LimitsConfig limits;
  UploadsConfig uploads;
  WatchConfig watch;
  WorkersConfig workers;
  MetricsConfig metrics;
  HttpConfig http;
};

/// Parses YAML text (`source` names it in messages). Errors: INVALID_ARGUMENT naming the key.
Result<ServerConfig> ParseServerConfig(std::string_view yaml_text, const std::string& source = "<config>",
                                       const std::string& base_dir = "");
/// Reads and parses a file. Errors: NOT_FOUND, INVALID_ARGUMENT (message starts with the path).
Result<ServerConfig> LoadServerConfig(const std::string& path);
/// What the executables (hdmapd, hdmap-worker) start from: the file at `path` (or the defaults
/// when `path` is empty), then `overrides` (their command-line flags), then ValidateServerConfig.
/// Errors: the loader's (NOT_FOUND, INVALID_ARGUMENT naming the key).
Result<ServerConfig> LoadServerConfigWith(const std::string& path, const std::function<void(ServerConfig&)>& overrides);

/// Range and consistency checks (also run by the parsers). Errors: INVALID_ARGUMENT naming the key.
Status ValidateServerConfig(const ServerConfig& config);

/// The settings of one job worker (hdmapd's in-process ones and hdmap-worker's) from `workers`.
workers::WorkerConfig MakeWorkerConfig(const WorkersConfig& w, std::string worker_id);
/// The store's settings from `storage` (and limits.max_upload_bytes), the database URL and the
/// S3 credentials resolved from their files or the environment. Errors: INVALID_ARGUMENT (a
/// file unreadable or empty; S3 credentials missing).
Result<storage::EmbeddedStoreConfig> MakeStoreConfig(const ServerConfig& c);

}  // namespace hdmap::server
