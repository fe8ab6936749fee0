// State shared by the four stores: the database, the file layer, the content-addressed tile
// blobs (files under root/blobs, or objects in S3), the clock and id generation (internal to
// hdmap_storage).
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <random>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "hdmap/storage/file_system.hpp"
#include "hdmap/storage/stores.hpp"
#include "postgres.hpp"
#include "s3.hpp"
#include "sql.hpp"

namespace hdmap::storage {

/// A blob written (durably) or found in the blob directory.
struct BlobRef {
  std::string sha256;        ///< lower-case hex: the file name under blobs/
  std::string content_hash;  ///< codec::ContentHash (XXH3-64 hex): verified on every read
  uint64_t bytes = 0;
};

class Engine {
 public:
  /// Creates the directories, opens and migrates the database, removes stale temp files.
  static Result<std::shared_ptr<Engine>> Open(const EmbeddedStoreConfig& config);

  const EmbeddedStoreConfig& config() const { return config_; }
  FileSystem& fs() { return *fs_; }
  sql::Database& db() { return *db_; }
  int64_t Now() const { return clock_(); }
  /// prefix + 16 random hex digits ("job-3f2a...").
  std::string NewId(std::string_view prefix);

  // ---- directories and paths
  const std::string& uploads_dir() const { return uploads_dir_; }
  const std::string& logs_dir() const { return logs_dir_; }
  std::string BlobPath(const std::string& sha256) const;
  std::string BlobDir(const std::string& sha256) const;
  std::string PartPath(const std::string& upload_id) const;
  std::string LogFilePath(const std::string& log_id) const;

  // ---- content-addressed blobs
  /// Hashes `bytes`. Files: unless an intact copy exists writes blobs/tmp/<unique> (write +
  /// fsync), renames it to blobs/ab/cdef... (creating blobs/ab/ and syncing blobs/ on its first
  /// use); does NOT sync blobs/ab/: call SyncBlobDirs with every ref before committing metadata
  /// that names them. S3: PUT of <prefix>blobs/ab/cdef... (durable once it returns; a PUT again
  /// of the same bytes is harmless and heals a damaged object).
  Result<BlobRef> WriteBlob(std::string_view bytes, std::string content_hash);
  /// Files: fsync of each distinct blob directory of `refs` (makes the renames durable). S3: nothing.
  Status SyncBlobDirs(const std::vector<BlobRef>& refs);
  /// Reads a blob and verifies size and content hash. Errors: DATA_LOSS (missing, short, wrong),
  /// and with S3 UNAVAILABLE / PERMISSION_DENIED (object store unreachable, credentials refused).
  Result<std::string> ReadBlob(const std::string& sha256, uint64_t bytes, const std::string& content_hash);

  /// Every stored blob (files under blobs/ab/, or the bucket's <prefix>blobs/ objects): its
  /// SHA-256 in `sha256`, its size in `bytes` (content_hash empty), with its last-write time.
  struct StoredBlob {
    std::string sha256;
    uint64_t bytes = 0;
    int64_t written_ns = 0;
  };
  Result<std::vector<StoredBlob>> ListBlobs();
  /// The current last-write times of the blobs still there (gone ones are absent): files, one
  /// listing per fan-out directory; S3, one HEAD each.
  Result<std::map<std::string, int64_t>> BlobWrittenNs(const std::vector<std::string>& sha256s);
  /// Removes a blob (gone already: OK).
  Status DeleteBlob(const std::string& sha256);
  /// The lock between commits naming blobs (shared) and the orphan sweeper (exclusive), inside
  /// a transaction: PostgreSQL advisory locks; SQLite's single writer already is one.
  static Status LockBlobs(sql::Connection& c, bool exclusive);

  /// A write that watchers care about (commits, job changes): `fn` in a Write (or
  /// WriteRowLocked) transaction followed, in it, by NOTIFY on PostgreSQL; the in-process
  /// subscribers run once it committed.
  Status WriteAnnounced(const std::function<Status(sql::Connection&)>& fn, bool row_locked = false);
  std::shared_ptr<ChangeFeed> changes() const;

  /// A per-upload mutex (serialises appends/commit of one upload inside this process).
  std::shared_ptr<std::mutex> UploadLock(const std::string& upload_id);

 private:
  Engine() = default;
  Status RemoveStaleTmp();
  Status EnsureBlobDir(const std::string& sha256);
  Status OpenS3();
  std::string S3Key(const std::string& sha256) const;

  class Feed;
  EmbeddedStoreConfig config_;
  std::shared_ptr<Feed> feed_;
  std::unique_ptr<sql::PgListener> listener_;  // PostgreSQL: other processes' changes
  std::shared_ptr<FileSystem> fs_;
  std::unique_ptr<sql::Database> db_;
  std::optional<s3::Client> s3_;  // tile blobs in S3 (config_.blobs_s3.bucket set), else files
  std::function<int64_t()> clock_;
  std::string blobs_dir_, tmp_dir_, uploads_dir_, logs_dir_;

  std::mutex id_mu_;
  std::mt19937_64 rng_;       // Guarded by id_mu_
  uint64_t tmp_counter_ = 0;  // Guarded by id_mu_

  std::array<std::atomic<bool>, 256> blob_dir_ready_{};  // fan-out directory created and synced

  std::mutex locks_mu_;
  std::unordered_map<std::string, std::weak_ptr<std::mutex>> upload_locks_;  // Guarded by locks_mu_
};

// ---- validation helpers shared by the stores

/// 1–128 of [A-Za-z0-9_.:-], not starting with '.'. INVALID_ARGUMENT naming `field`.
Status ValidateId(std::string_view field, std::string_view id);
/// 1–64 of [A-Za-z0-9_.-].
Status ValidateMapId(std::string_view id);
/// limit 0 → 100, capped at 10,000.
uint32_t ClampLimit(uint32_t limit);
/// Runs fn(0..n-1) on up to `max_threads` threads (this one included) and returns the error of
/// the lowest index that failed. With `stop_on_error`, indices not yet started when something
/// failed are skipped.
Status ParallelFor(size_t n, int max_threads, bool stop_on_error, const std::function<Status(size_t)>& fn);
/// ABORTED (status.hpp has no factory for it).
inline Status AbortedError(std::string message) { return {StatusCode::kAborted, std::move(message)}; }

}  // namespace hdmap::storage
