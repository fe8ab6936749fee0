/// @file file_system.hpp
/// @brief The file layer under the embedded store: every write, fsync, rename and removal the
/// store makes on its blob, upload and log files goes through a `FileSystem`.
///
/// The default (`PosixFileSystem()`) calls open/write/fdatasync/rename/fsync(dir) directly. Tests
/// pass their own implementation in `EmbeddedStoreConfig::fs` to record the order of calls
/// (durability: the fsyncs happen before each acknowledgement) or to inject failures (a full disk
/// returns RESOURCE_EXHAUSTED). SQLite's own files (hdmap.db, -wal, -shm) do not go through this
/// layer: SQLite does its own I/O and fsyncs (synchronous=FULL).
///
/// Error mapping of the POSIX implementation: ENOENT → NOT_FOUND, EEXIST → ALREADY_EXISTS,
/// ENOSPC/EDQUOT/EFBIG → RESOURCE_EXHAUSTED, EACCES/EPERM → PERMISSION_DENIED, EIO → DATA_LOSS,
/// anything else → INTERNAL; every message names the path and the call.
///
/// Paths are plain strings (absolute or relative to the working directory); no normalisation.
/// Thread safety: a FileSystem may be used from any thread; one WritableFile from one thread.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "hdmap/core/status.hpp"

namespace hdmap::storage {

/// An open file being written. Destruction closes it (without a sync).
class WritableFile {
 public:
  virtual ~WritableFile() = default;
  /// Appends all of `data` at the end of the file (retrying short writes). On error some
  /// prefix of `data` may have been written.
  virtual Status Append(std::string_view data) = 0;
  /// Makes everything appended so far durable (fdatasync: data and the size, which is the
  /// metadata needed to read it back). Does not sync the directory entry: see SyncDir.
  virtual Status Sync() = 0;
  /// Closes the file; errors from close(2) are reported (NFS reports write errors there).
  virtual Status Close() = 0;
  virtual const std::string& path() const = 0;
};

enum class OpenMode {
  kCreateExclusive = 0,  ///< a new file; ALREADY_EXISTS if it exists
  kTruncate = 1,         ///< create or truncate to 0
  kAppend = 2,           ///< an existing file, positioned at its end; NOT_FOUND if missing
};

struct DirEntry {
  std::string name;  ///< file name (no directory)
  bool is_dir = false;
  uint64_t size = 0;     ///< bytes (regular files)
  int64_t mtime_ns = 0;  ///< last modification, ns since the Unix epoch
};

class FileSystem {
 public:
  virtual ~FileSystem() = default;
  virtual Result<std::unique_ptr<WritableFile>> OpenWritable(const std::string& path, OpenMode mode) = 0;
  /// fsync of a directory: makes the entries created, renamed or removed in it durable.
  virtual Status SyncDir(const std::string& dir) = 0;
  /// Atomic rename(2) (replaces `to` if it exists). Not durable until SyncDir of both parents.
  virtual Status Rename(const std::string& from, const std::string& to) = 0;
  /// Removes a file. NOT_FOUND if it does not exist.
  virtual Status Remove(const std::string& path) = 0;
  /// Sets a file's modification time to now. NOT_FOUND if it does not exist.
  virtual Status Touch(const std::string& path) = 0;
  /// Cuts (or extends with zeros) a file to `size` bytes and fdatasyncs it.
  virtual Status Truncate(const std::string& path, uint64_t size) = 0;
  /// mkdir; OK if the directory already exists. The parent must exist.
  virtual Status CreateDir(const std::string& path) = 0;
  /// Size of a regular file. NOT_FOUND if missing.
  virtual Result<uint64_t> FileSize(const std::string& path) = 0;
  /// Reads up to `length` bytes from `offset` (fewer at the end of the file). NOT_FOUND if missing.
  virtual Result<std::string> ReadRange(const std::string& path, uint64_t offset, uint64_t length) = 0;
  /// Reads a whole file; RESOURCE_EXHAUSTED if it is larger than `max_bytes`.
  virtual Result<std::string> ReadFile(const std::string& path, uint64_t max_bytes) = 0;
  /// Entries of a directory except "." and "..", sorted by name.
  virtual Result<std::vector<DirEntry>> ListDir(const std::string& dir) = 0;
};

/// The POSIX implementation (a process-wide shared instance; stateless).
std::shared_ptr<FileSystem> PosixFileSystem();

/// "a" + "/" + "b" (no doubled separator).
std::string JoinPath(std::string_view a, std::string_view b);

/// Replaces `path` with `data` atomically and durably: writes `path` + ".tmp", fdatasyncs it,
/// renames it over `path` and fsyncs the parent directory. Readers see the old content or the
/// new, never a part. On error the temp file is removed and `path` is unchanged.
Status WriteFileAtomically(FileSystem& fs, const std::string& path, std::string_view data);

}  // namespace hdmap::storage
