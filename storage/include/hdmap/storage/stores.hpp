/// @file stores.hpp
/// @brief The storage interfaces of hdmap: TileStore, LogStore, JobQueue, ReportStore.
///
/// server/ and workers/ talk to storage only through these interfaces, so the embedded default
/// (SQLite in WAL mode for metadata + content-addressed blob files written with write + fsync +
/// rename; `OpenEmbeddedStore`) and a later PostgreSQL backend are interchangeable. Server and
/// workers share nothing else: one process and a split deployment run the same code.
///
/// Guarantees every implementation gives (tested in tests/storage):
///  - Tile versions are monotonic per tile, and every commit advances the map-wide sequence
///    number (the "map version") by one. A tile version is immutable once committed; readers
///    never see a half-written tile (blobs are durable before the metadata that names them).
///  - `CommitJob` is atomic: a job's tile versions and its change report commit together or not
///    at all, and a job is applied at most once per map (a second commit of the same job id is
///    ALREADY_EXISTS and changes nothing), so a retried job never double-counts.
///  - An upload chunk is acknowledged (AppendChunk returns) only once durable: data and
///    directory fsync'd.
///  - Jobs carry leases: a job whose worker stops heart-beating is leased again after expiry.
/// Errors are hdmap::Status codes: NOT_FOUND, ALREADY_EXISTS, FAILED_PRECONDITION (wrong state),
/// ABORTED (lost lease / concurrent change), INVALID_ARGUMENT, DATA_LOSS (corrupt blob or
/// database), RESOURCE_EXHAUSTED (disk full: nothing already acknowledged is lost).
/// Thread safety: every method may be called concurrently from any thread.
///
/// Identifiers (map, job, log, vehicle, upload, report, region, worker ids) are 1–128 characters
/// of [A-Za-z0-9_.:-] not starting with '.' (map ids: 1–64 of [A-Za-z0-9_.-]); anything else
/// is INVALID_ARGUMENT naming the field. `limit` fields: 0 means 100, at most 10,000.
/// The embedded store's schema, file layout and durability argument: docs/storage.md.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/storage/file_system.hpp"

namespace hdmap::storage {

// ---------------------------------------------------------------------------------- maps/tiles

enum class ReviewPolicy { kAutoMerge = 0, kReview = 1 };

struct MapInfo {
  std::string map_id;          ///< [A-Za-z0-9_.-]{1,64}
  std::string projector_yaml;  ///< Autoware map_projector_info.yaml text (geo-referencing)
  core::TileConfig tile_config;
  ReviewPolicy review_policy = ReviewPolicy::kAutoMerge;
  uint32_t confirmations_k = 1;  ///< a change region is confirmed once seen in K logs
  int64_t created_ns = 0;
  uint64_t map_version = 0;  ///< map-wide sequence number of the latest commit (0: none)
};

struct TileVersionInfo {
  std::string map_id;
  core::TileKey key;
  uint64_t version = 0;      ///< per tile, 1, 2, 3...
  uint64_t map_version = 0;  ///< the map version of the commit that wrote it
  std::string job_id;        ///< the job (or base-map import) that produced it
  bool deleted = false;      ///< a deletion marker (the tile no longer exists at this version)
  std::string exact_hash;    ///< ContentHash of the exact blob (ETag)
  std::string compact_hash;  ///< ContentHash of the compact blob (what clients compare)
  uint64_t exact_bytes = 0, compact_bytes = 0;
  int64_t created_ns = 0;
};

/// One tile of a commit: both codec profiles of the same content (or a deletion).
struct TileWrite {
  core::TileKey key;
  std::string exact_blob;    ///< codec kExact (empty when deleted)
  std::string compact_blob;  ///< codec kCompact (empty when deleted)
  bool deleted = false;
  /// Optimistic concurrency: the tile version this write was computed from (0: there was no live
  /// tile). When set, CommitJob fails with ABORTED unless the tile's latest version is still
  /// that one (0 also matches a tile whose latest version is a deletion), so two jobs that
  /// started from the same snapshot cannot overwrite each other's contribution. Unset: no check
  /// (base-map imports that replace a tile whole).
  std::optional<uint64_t> base_version;
};

enum class ChangeType { kAdded = 0, kRemoved = 1, kChanged = 2 };
enum class RegionState { kCandidate = 0, kConfirmed = 1 };
enum class ReviewState { kPending = 0, kAccepted = 1, kRejected = 2 };

struct ChangeRegion {
  std::string region_id;  ///< stable across reports: the same region seen again keeps its id
  std::string map_id;
  ChangeType type = ChangeType::kAdded;
  core::Vec3 bbox_min = core::Vec3::Zero(), bbox_max = core::Vec3::Zero();  ///< map frame (m)
  double volume_m3 = 0.0;
  double confidence = 0.0;  ///< [0, 1]
  double centroid_lat_deg = 0.0, centroid_lon_deg = 0.0;
  std::vector<core::TileKey> tiles;
  uint32_t supporting_frames = 0;
  uint32_t supporting_logs = 0;  ///< distinct logs that saw it (confirmation counts these)
  RegionState state = RegionState::kCandidate;
  ReviewState review = ReviewState::kPending;
  std::string review_comment, reviewer;
  std::vector<std::string> job_ids;  ///< jobs whose evidence supports it
  int64_t first_seen_ns = 0, last_seen_ns = 0;
  /// Opaque per-region payload the workers keep (held-aside evidence, cell list: codec bytes).
  std::string held_evidence;
  /// The map version of the commit that last wrote this region (set by the store; ignored in a
  /// JobCommit; 0 for regions written before schema v5). Reviews do not change it.
  uint64_t revision = 0;
};

struct ChangeReport {
  std::string report_id;  ///< empty in a JobCommit: assigned "rep:<map_id>:<job_id>"
  std::string map_id;
  std::string job_id;
  int64_t created_ns = 0;
  /// Regions this job created or updated, as they were at this report. A region id left empty
  /// in a JobCommit is assigned "reg:<map_version>:<index>". The store owns the review fields
  /// (review, review_comment, reviewer: changed only by ReportStore::Review), so a commit that
  /// updates a reviewed region keeps its review. Report snapshots do not keep `held_evidence`
  /// (only the region's latest state does: GetRegion / ListRegions).
  std::vector<ChangeRegion> regions;
  std::string summary_json;  ///< counts, quality figures (free-form JSON object)
};

/// Optimistic concurrency for the change-region ledger, as TileWrite::base_version is for
/// tiles: the job read the map's regions when the map was at `read_at_map_version`, and its
/// report depends on what it read within the x/y box [min, max] (map frame). CommitJob fails with
/// ABORTED when a later commit wrote a region (ChangeRegion::revision > read_at_map_version)
/// whose box meets that box, or any region the report names; the job then re-reads the ledger
/// and recomputes its regions.
struct RegionGuard {
  uint64_t read_at_map_version = 0;
  core::Vec3 min = core::Vec3::Zero(), max = core::Vec3::Zero();  ///< z ignored
};

/// Everything one job publishes, committed atomically (tiles + report + job-applied marker).
struct JobCommit {
  std::string map_id;
  std::string job_id;
  std::vector<TileWrite> tiles;
  std::optional<ChangeReport> report;
  std::optional<RegionGuard> region_guard;  ///< unset: no check (base-map imports, tests)
};

/// What one SweepOrphanBlobs did.
struct BlobSweep {
  uint64_t examined = 0;                    ///< blobs listed (files under blobs/, or objects under <prefix>blobs/)
  uint64_t orphans = 0;                     ///< named by no tile version and last written before the grace
  uint64_t deleted = 0, bytes_deleted = 0;  ///< 0 with dry_run
};

struct TileQuery {
  std::string map_id;
  std::optional<std::pair<core::Vec3, core::Vec3>> bbox;  ///< x/y box in the map frame (z ignored)
  std::optional<uint64_t> at_map_version;                 ///< state as of this map version (default: latest)
  bool include_deleted = false;
  /// Keyset paging: only tiles after this key in the listing's (ix, iy) order ...
  std::optional<core::TileKey> after_key;
  uint32_t limit = 0;  ///< ... and at most this many (0 = all)
};

class TileStore {
 public:
  virtual ~TileStore() = default;
  /// Errors: ALREADY_EXISTS, INVALID_ARGUMENT (bad id or tile config).
  virtual Status CreateMap(const MapInfo& map) = 0;
  virtual Result<MapInfo> GetMap(const std::string& map_id) = 0;
  virtual Result<std::vector<MapInfo>> ListMaps() = 0;
  virtual Status UpdateMapSettings(const std::string& map_id, ReviewPolicy policy, uint32_t confirmations_k) = 0;
  /// Atomic publish; returns the new map version (every commit advances it by one, also one with
  /// only a report). Blobs are fully decoded and checked against the map (map id, key, tile
  /// size, layer resolutions) before anything is written. Errors: NOT_FOUND (map),
  /// ALREADY_EXISTS (job already applied: nothing changes), INVALID_ARGUMENT (a blob that does
  /// not decode, or whose key/map id/config disagrees with the TileWrite or map; a key twice;
  /// a report whose map/job id differs from the commit's), FAILED_PRECONDITION (deleting a tile
  /// that has no live version), ABORTED (a write's base_version is no longer the tile's latest,
  /// or the region_guard saw a region written since: another job committed first; nothing
  /// changes, recompute from a fresh snapshot and retry),
  /// RESOURCE_EXHAUSTED (disk full: nothing changes).
  virtual Result<uint64_t> CommitJob(const JobCommit& commit) = 0;
  virtual Result<bool> IsJobApplied(const std::string& map_id, const std::string& job_id) = 0;
  /// The tile versions (incl. deletion markers) the commit of `job_id` wrote, sorted by key.
  /// Errors: NOT_FOUND (map, or the job was never applied to it).
  virtual Result<std::vector<TileVersionInfo>> JobTiles(const std::string& map_id, const std::string& job_id) = 0;
  /// Deletes the blobs (files or S3 objects) that no tile version names and that were last
  /// written more than `grace_ns` ago: what a commit that failed between its blobs and its rows
  /// left behind. Safe while commits run: a commit writes its blobs (or refreshes the time of a
  /// reused one) before its rows, and each deletion is decided under the commit lock on the
  /// blob's current time and rows, so a blob a commit is about to name is never deleted (with a
  /// grace longer than a commit takes). `dry_run`: count only. Errors: INVALID_ARGUMENT
  /// (grace_ns < 0), the blob store's (UNAVAILABLE).
  virtual Result<BlobSweep> SweepOrphanBlobs(int64_t grace_ns, bool dry_run) = 0;
  /// Latest (or as-of) version of every tile matching the query, sorted by key. Errors:
  /// NOT_FOUND (map), INVALID_ARGUMENT (non-finite or inverted bbox), OUT_OF_RANGE (at_map_version
  /// beyond the map's version).
  virtual Result<std::vector<TileVersionInfo>> ListTiles(const TileQuery& query) = 0;
  /// One tile version (0 = latest). A deletion marker is returned as such (`deleted`).
  /// Errors: NOT_FOUND (map, tile or version).
  virtual Result<TileVersionInfo> GetTileInfo(const std::string& map_id, core::TileKey key, uint64_t version = 0) = 0;
  /// The blob of a tile version (0 = latest) in a profile (1 = exact, 2 = compact), verified
  /// against its recorded size and content hash on every read. Errors: NOT_FOUND (also a
  /// deleted version), INVALID_ARGUMENT (profile), DATA_LOSS (blob missing or not matching).
  virtual Result<std::string> ReadTileBlob(const std::string& map_id, core::TileKey key, uint64_t version,
                                           int profile) = 0;
  /// Tile versions (incl. deletion markers) committed after `map_version`, latest per tile,
  /// sorted by key. Errors: NOT_FOUND (map), OUT_OF_RANGE (map_version beyond the map's).
  virtual Result<std::vector<TileVersionInfo>> ChangedSince(const std::string& map_id, uint64_t map_version) = 0;
};

// -------------------------------------------------------------------------------------- uploads

enum class UploadState { kOpen = 0, kCommitted = 1, kExpired = 2 };

struct UploadRequest {
  std::string log_id;
  std::string vehicle_id;
  std::string map_id;
  uint64_t size_bytes = 0;  ///< total size announced by the client (> 0)
  std::string sha256_hex;   ///< whole-log hash, verified at commit
};

struct UploadInfo {
  std::string upload_id;
  UploadRequest request;
  UploadState state = UploadState::kOpen;
  uint64_t durable_offset = 0;  ///< bytes acknowledged so far
  std::string job_id;           ///< set when committed
  int64_t created_ns = 0, updated_ns = 0;
};

/// The validation state of an open upload at a chunk boundary (LogStore::SaveUploadCheckpoint).
struct UploadCheckpoint {
  uint64_t offset = 0;  ///< the chunk boundary it describes; at most the durable offset
  std::string state;    ///< opaque to the store (the upload validator's serialized state)
};
inline constexpr size_t kMaxUploadCheckpointBytes = 1u << 20;

class LogStore {
 public:
  virtual ~LogStore() = default;
  /// Starts (or resumes: same log id + hash + size returns the open upload) an upload.
  /// Errors: ALREADY_EXISTS with the existing job id in the message when this log (log id +
  /// hash) was already committed: it is never processed twice. NOT_FOUND (map),
  /// INVALID_ARGUMENT (ids, size 0 or above the configured maximum, hash not 64 hex digits),
  /// FAILED_PRECONDITION (the log id is committed, or open, with another hash or size).
  virtual Result<UploadInfo> BeginUpload(const UploadRequest& request) = 0;
  /// Appends bytes at `offset`; returns the new durable offset after fsync. A retried chunk
  /// (offset < durable offset, same bytes) is idempotent. Errors: FAILED_PRECONDITION (gap,
  /// conflicting bytes, upload not open, beyond the announced size), RESOURCE_EXHAUSTED.
  virtual Result<uint64_t> AppendChunk(const std::string& upload_id, uint64_t offset, std::string_view data) = 0;
  virtual Result<UploadInfo> GetUpload(const std::string& upload_id) = 0;
  /// Verifies size and SHA-256 of the stored bytes, makes the log permanent (moved to
  /// logs/<log_id>.hdlog, readable through LogPath). Idempotent.
  /// Errors: DATA_LOSS (hash mismatch: the upload stays open, reset to offset 0, so the client
  /// re-sends it), FAILED_PRECONDITION (incomplete, expired).
  virtual Result<UploadInfo> CommitUpload(const std::string& upload_id) = 0;
  /// Records the job created for a committed upload (idempotent for the same job). Errors:
  /// NOT_FOUND (upload or job), FAILED_PRECONDITION (not committed, or another job recorded).
  virtual Status SetUploadJob(const std::string& upload_id, const std::string& job_id) = 0;
  /// Path of a committed log file (read with storage/log's LogReader; streamed, never loaded).
  virtual Result<std::string> LogPath(const std::string& log_id) = 0;
  /// Saves the validation state of an open upload at chunk boundary `checkpoint.offset`, replacing
  /// the one before, so that a server that restarts resumes checking there instead of at byte 0.
  /// Cleared when the upload commits, expires or is reset. Errors: NOT_FOUND, FAILED_PRECONDITION
  /// (not open; offset beyond the durable offset), INVALID_ARGUMENT (over kMaxUploadCheckpointBytes).
  virtual Status SaveUploadCheckpoint(const std::string& upload_id, const UploadCheckpoint& checkpoint) = 0;
  /// The last checkpoint saved (offset 0 and an empty state when none). Errors: NOT_FOUND.
  virtual Result<UploadCheckpoint> LoadUploadCheckpoint(const std::string& upload_id) = 0;
  /// Expires open uploads not touched since `older_than_ns` (their bytes are deleted), and
  /// removes stray .part files older than that. Returns the number of uploads expired.
  virtual Result<size_t> ExpireUploads(int64_t older_than_ns) = 0;
};

// ----------------------------------------------------------------------------------------- jobs

enum class JobState { kQueued = 0, kRunning = 1, kSucceeded = 2, kFailed = 3, kCancelled = 4 };

struct JobProgress {
  std::string stage;  ///< "register", "dynamic", "change", "update"
  uint64_t frames_done = 0, frames_total = 0;
  double eta_s = 0.0;
};

/// What a job does.
enum class JobKind : int {
  kDriveLog = 0,     ///< process the drive log `log_id` (uploaded by `vehicle_id`)
  kReviewApply = 1,  ///< apply the change region `target_id`, accepted by an engineer
  kRevert = 2,       ///< undo the applied job `target_id`
};
const char* JobKindName(JobKind k);  ///< "drive_log", "review_apply", "revert"

/// A job to enqueue. Drive-log jobs name a log and vehicle and no target; review-apply and
/// revert jobs name a target and no log or vehicle.
struct JobSpec {
  std::string map_id;
  JobKind kind = JobKind::kDriveLog;
  std::string log_id, vehicle_id;
  std::string target_id;
  static JobSpec DriveLog(std::string map_id, std::string log_id, std::string vehicle_id) {
    return {std::move(map_id), JobKind::kDriveLog, std::move(log_id), std::move(vehicle_id), {}};
  }
  static JobSpec ReviewApply(std::string map_id, std::string region_id) {
    return {std::move(map_id), JobKind::kReviewApply, {}, {}, std::move(region_id)};
  }
  static JobSpec Revert(std::string map_id, std::string job_id) {
    return {std::move(map_id), JobKind::kRevert, {}, {}, std::move(job_id)};
  }
};

struct Job {
  std::string job_id;
  std::string map_id;
  JobKind kind = JobKind::kDriveLog;
  std::string log_id;      ///< drive-log jobs
  std::string vehicle_id;  ///< drive-log jobs
  std::string target_id;   ///< review-apply jobs: the region; revert jobs: the job reverted
  JobState state = JobState::kQueued;
  uint32_t attempts = 0;
  std::string lease_owner;
  int64_t lease_expiry_ns = 0;
  JobProgress progress;
  std::string result;  ///< serialized job result (proto bytes, set on success or failure)
  std::string error;   ///< why it failed
  bool cancel_requested = false;
  int64_t created_ns = 0, updated_ns = 0;
};

struct JobFilter {
  std::optional<std::string> map_id, vehicle_id, log_id;
  std::optional<JobKind> kind;
  std::optional<JobState> state;
  uint32_t limit = 100;
  /// Keyset paging: only jobs that come after this one (its created_ns and job_id) in the
  /// newest-first order; a job of that id no longer stored still bounds by its created_ns.
  std::optional<std::pair<int64_t, std::string>> after;
};

/// The queue at a glance (what monitoring samples).
struct JobQueueStats {
  uint64_t queued = 0, running = 0;
  int64_t oldest_queued_created_ns = 0;  ///< 0 when nothing is queued
};

class JobQueue {
 public:
  virtual ~JobQueue() = default;
  /// Counts of queued and running jobs and the oldest queued job's creation time (one query).
  virtual Result<JobQueueStats> Stats() = 0;
  /// Idempotent per (map_id, kind, log_id, target_id): a second call returns the existing job
  /// (whatever its state), so a crash between CommitUpload and SetUploadJob never creates a
  /// second job, nor a repeated review or revert request a second apply. Errors: NOT_FOUND
  /// (map), INVALID_ARGUMENT (ids, or fields the kind does not take).
  virtual Result<Job> Enqueue(const JobSpec& spec) = 0;
  /// A drive-log job (JobSpec::DriveLog).
  Result<Job> Enqueue(const std::string& map_id, const std::string& log_id, const std::string& vehicle_id) {
    return Enqueue(JobSpec::DriveLog(map_id, log_id, vehicle_id));
  }
  /// Leases the oldest queued (or lease-expired running) job, or nullopt; `attempts` counts
  /// leases. A lease-expired job that already had the configured maximum of attempts fails
  /// instead ("lease expired N times"); a lease-expired job with a cancel request is cancelled.
  virtual Result<std::optional<Job>> Lease(const std::string& worker_id, int64_t lease_ms) = 0;
  /// Extends the lease and records progress. Errors: ABORTED (lease lost: another worker holds
  /// it, the job ended, or the lease expired), CANCELLED (cancel requested: the lease is still
  /// extended; the worker stops and calls Finish with kCancelled), NOT_FOUND.
  virtual Status Heartbeat(const std::string& job_id, const std::string& worker_id, int64_t lease_ms,
                           const JobProgress& progress) = 0;
  /// Ends a leased job (kSucceeded, kFailed or kCancelled). Errors: ABORTED (lease lost).
  virtual Status Finish(const std::string& job_id, const std::string& worker_id, JobState final_state,
                        const std::string& result, const std::string& error) = 0;
  /// Gives a leased job back unfinished (a worker draining on shutdown): queued again at once for
  /// any worker, its progress cleared, and the lease not counted in `attempts`. A job with a
  /// cancel request is cancelled instead. Errors: ABORTED (lease lost), NOT_FOUND.
  virtual Status Release(const std::string& job_id, const std::string& worker_id) = 0;
  /// Cancels a queued job at once; a running one at its next heartbeat. Errors: NOT_FOUND,
  /// FAILED_PRECONDITION (already finished).
  virtual Status Cancel(const std::string& job_id) = 0;
  virtual Result<Job> Get(const std::string& job_id) = 0;
  /// Newest first.
  virtual Result<std::vector<Job>> List(const JobFilter& filter) = 0;
};

// -------------------------------------------------------------------------------------- reports

struct ReportFilter {
  std::string map_id;
  std::optional<std::pair<core::Vec3, core::Vec3>> bbox;  ///< x/y box, map frame
  std::optional<int64_t> since_ns, until_ns;
  std::optional<ChangeType> type;
  std::optional<RegionState> state;
  std::optional<ReviewState> review;
  double min_confidence = 0.0;
  uint32_t limit = 100;
  /// Keyset paging: only regions after (last_seen_ns, region_id) in the listing's order (most
  /// recently seen first, then by id). A region seen again while a client pages moves to the
  /// front: it is not listed twice, and a new listing shows it.
  std::optional<std::pair<int64_t, std::string>> after;
};

class ReportStore {
 public:
  virtual ~ReportStore() = default;
  /// Regions (latest state) matching the filter, most recently seen first. bbox: the region's
  /// x/y box overlaps it; since/until: [first_seen_ns, last_seen_ns] overlaps [since, until].
  /// Errors: INVALID_ARGUMENT (empty map id, bad bbox, min_confidence outside [0, 1]).
  virtual Result<std::vector<ChangeRegion>> ListRegions(const ReportFilter& filter) = 0;
  virtual Result<ChangeRegion> GetRegion(const std::string& map_id, const std::string& region_id) = 0;
  /// Newest first.
  virtual Result<std::vector<ChangeReport>> ListReports(const std::string& map_id, uint32_t limit) = 0;
  virtual Result<ChangeReport> GetReport(const std::string& report_id) = 0;
  /// Accept or reject a region (review_state kAccepted/kRejected). Errors: NOT_FOUND,
  /// FAILED_PRECONDITION (already reviewed), INVALID_ARGUMENT (decision kPending).
  virtual Status Review(const std::string& map_id, const std::string& region_id, ReviewState decision,
                        const std::string& comment, const std::string& reviewer) = 0;
};

// ------------------------------------------------------------------------------ embedded store

/// Version of the SQLite schema this binary writes (docs/storage.md lists the history).
inline constexpr int kEmbeddedSchemaVersion = 5;

/// An S3-compatible bucket for the tile blobs (AWS S3, MinIO, Ceph RGW, Swift's s3api), signed
/// with AWS Signature V4. Objects are immutable and content-addressed:
/// `<prefix>blobs/<first 2 hex digits of the SHA-256>/<other 62>`, so any CDN or cache may serve
/// them; every read is checked against its recorded size and content hash.
struct S3Config {
  std::string endpoint;                ///< "https://s3.eu-central-1.amazonaws.com", "http://minio:9000"
  std::string region = "us-east-1";    ///< the SigV4 signing region
  std::string bucket;                  ///< empty: tile blobs are files under root/blobs
  std::string prefix;                  ///< key prefix, e.g. "hdmap/" ([A-Za-z0-9/._-])
  std::string access_key, secret_key;  ///< never logged
  bool path_style = true;              ///< endpoint/bucket/key; false: bucket.endpoint-host/key
  bool create_bucket = false;          ///< create the bucket at open when it does not exist
  int64_t timeout_ms = 30000;          ///< per request, >= 100
  int attempts = 4;                    ///< tries of a request failing transiently (5xx, 429, network)
};

struct EmbeddedStoreConfig {
  std::string root;  ///< directory: hdmap.db (SQLite, WAL) + blobs/ + logs/ + uploads/
  /// Where the metadata lives. Empty: SQLite at <root>/hdmap.db, the embedded default. A libpq
  /// connection string or URI ("postgresql://hdmap@db:5432/hdmap", "host=db dbname=hdmap"):
  /// PostgreSQL, so that any number of processes on any hosts share the store (schema migrated
  /// at open under an advisory lock; docs/storage.md). Blobs, logs and uploads stay under `root`,
  /// which those processes must then share. Never logged (it may hold a password).
  std::string database_url;
  int database_connections = 8;  ///< PostgreSQL sessions per process, [1, 256]
  /// Tile blobs in this bucket when `blobs_s3.bucket` is set (checked at open: reachable, the
  /// credentials accepted), else files under root/blobs. A commit PUTs its blobs (each PUT
  /// acknowledged is durable) before the transaction that names them.
  S3Config blobs_s3;
  bool fsync = true;               ///< false only in benchmarks/tests that say so
  int64_t busy_timeout_ms = 5000;  ///< SQLite busy timeout
  /// The file layer for blobs, uploads and logs (null: PosixFileSystem()). Tests hook it.
  std::shared_ptr<FileSystem> fs;
  /// Time source, ns since the Unix epoch (null: the system clock). Leases, expiry, timestamps.
  std::function<int64_t()> clock_ns;
  /// SQLite reader connections (WAL: reads run beside the one writer). 0: every read shares
  /// the writer connection and its mutex.
  int read_connections = 4;
  uint32_t max_job_attempts = 5;  ///< a job whose lease expired this many times fails
  /// Threads that decode (validate) and write one commit's blobs. Parallel fdatasyncs let the
  /// file system's journal batch them (measured: docs/storage.md).
  int commit_threads = 4;
  uint64_t max_upload_bytes = 64ull << 30;  ///< largest announced upload (bytes)
  uint64_t max_blob_bytes = 1ull << 30;     ///< largest tile blob read back (bytes)
  /// blobs/tmp/ files older than this (crashed writes) are removed when the store opens.
  int64_t stale_tmp_ns = 3'600'000'000'000;
};

/// The four stores over one SQLite database and one blob directory.
/// Wakes watchers when the store changed: a commit to any map, or a job enqueued, leased,
/// progressed, finished, released or cancelled. In the process that made the change always; from
/// other processes on PostgreSQL (LISTEN/NOTIFY, channel "hdmap_changes"). A wake-up says only
/// "look again": subscribers re-read the store, so a missed or spurious one costs at most a
/// poll. Callbacks run on the store's threads and must not block.
class ChangeFeed {
 public:
  virtual ~ChangeFeed() = default;
  virtual uint64_t Subscribe(std::function<void()> on_change) = 0;
  virtual void Unsubscribe(uint64_t id) = 0;
};

struct Stores {
  std::shared_ptr<TileStore> tiles;
  std::shared_ptr<LogStore> logs;
  std::shared_ptr<JobQueue> jobs;
  std::shared_ptr<ReportStore> reports;
  std::string metadata;  ///< where the metadata lives, for logs: "sqlite" or "postgres"
  std::shared_ptr<ChangeFeed> changes;
};

/// Opens (creating and migrating as needed) the store: SQLite, or PostgreSQL when
/// `database_url` is set. Several processes may open the same root (SQLite locking; uploads of
/// one upload id must come through one process).
/// Errors: UNAVAILABLE (cannot open), DATA_LOSS (corrupt database), FAILED_PRECONDITION
/// (schema newer than this binary, or not an hdmap database), INVALID_ARGUMENT (config).
Result<Stores> OpenEmbeddedStore(const EmbeddedStoreConfig& config);

struct CopyStats {
  uint64_t maps = 0, tile_versions = 0, blobs = 0, blob_bytes = 0, jobs = 0, uploads = 0, logs = 0, reports = 0,
           regions = 0;
};

/// Copies the whole store `from` into the empty store `to` (hdmapd migrate-store: an embedded
/// store into PostgreSQL + S3, or any backend into any other). Blobs are read back and verified,
/// then written to the destination; drive logs and open uploads' bytes are copied (unless both
/// stores have the same root); then every row (maps, tile versions, jobs with their queue order,
/// uploads with their checkpoints, logs, reports, regions with their reviews) is inserted in one
/// transaction, so the destination is either empty or complete, and a failed copy can be run
/// again. Stop every process writing `from` first. Errors: FAILED_PRECONDITION (the destination
/// holds maps, uploads or jobs), DATA_LOSS (a source blob does not match its hash), and the
/// stores' own open and write errors.
Result<CopyStats> CopyStore(const EmbeddedStoreConfig& from, const EmbeddedStoreConfig& to);

}  // namespace hdmap::storage
