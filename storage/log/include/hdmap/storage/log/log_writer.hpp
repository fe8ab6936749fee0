/// @file log_writer.hpp
/// @brief LogWriter: streams a drive log (one DriveLogHeader, then DriveLogFrames) to a file in the
/// chunked, CRC-checked layout of log_format.hpp / docs/formats.md.
///
/// Crash safety: the log is written to a temporary file `.<name>.tmp-XXXXXX` in the destination
/// directory. Close() appends the end-of-log chunk, fsyncs the file, renames it to the final name
/// and fsyncs the directory. So the final name only ever holds a complete, durable log; a crash or
/// an error before Close() leaves at most a temporary file (removed by the destructor when the
/// process survives; after a crash, whoever owns the directory may delete `.*.tmp-*`).
///
/// Memory: one write buffer (LogWriterConfig::buffer_bytes) plus one serialized frame at a time.
/// Messages are written exactly as given (no field is filled in or changed), so a reader returns
/// bit-identical messages. Not thread-safe: one writer per thread.
///
/// @code
///   HDMAP_ASSIGN_OR_RETURN(auto writer, LogWriter::Open("/data/logs/drive_0001.hdlog"));
///   HDMAP_RETURN_IF_ERROR(writer->WriteHeader(header));
///   for (const auto& frame : frames) HDMAP_RETURN_IF_ERROR(writer->WriteFrame(frame));
///   HDMAP_RETURN_IF_ERROR(writer->Close());
/// @endcode
#pragma once

#include <sys/types.h>
#include <cstdint>
#include <memory>
#include <string>

#include "hdmap/core/status.hpp"
#include "hdmap/logformat/log_format.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::storage {

struct LogWriterConfig {
  /// Largest serialized message (chunk payload) the writer accepts; a bigger one is refused with
  /// INVALID_ARGUMENT so the writer never produces a chunk readers would reject. <= 2 GiB - 1.
  uint64_t max_chunk_bytes = kDefaultMaxChunkBytes;
  /// fsync the file before the rename and the directory after it (off only for throwaway logs).
  bool sync = true;
  /// Replace an existing file at the final path. When false, Open() fails with ALREADY_EXISTS if
  /// the path exists and Close() never replaces a file that appeared meanwhile.
  bool overwrite = false;
  /// Permission bits of the finished log.
  mode_t file_mode = 0644;
  /// Size of the write buffer; chunks at least this large bypass it.
  size_t buffer_bytes = 1 << 20;
};

class LogWriter {
 public:
  /// Creates the temporary file next to `path`. NOT_FOUND if the directory does not exist,
  /// ALREADY_EXISTS (see LogWriterConfig::overwrite), INVALID_ARGUMENT for a bad path or config.
  static Result<std::unique_ptr<LogWriter>> Open(const std::string& path, const LogWriterConfig& config = {});

  /// Abandons the log (removes the temporary file) unless Close() succeeded.
  ~LogWriter();
  LogWriter(const LogWriter&) = delete;
  LogWriter& operator=(const LogWriter&) = delete;

  /// Writes chunk 0. Exactly once, before any frame (else FAILED_PRECONDITION).
  Status WriteHeader(const hdmap::v1::DriveLogHeader& header);
  /// Appends one frame. INVALID_ARGUMENT (writer still usable) if it serializes to more than
  /// max_chunk_bytes; an I/O error (INTERNAL, RESOURCE_EXHAUSTED on a full disk) is sticky.
  Status WriteFrame(const hdmap::v1::DriveLogFrame& frame);
  /// Finishes the log: end chunk, flush, fsync, rename to the final path, fsync the directory.
  /// On error the temporary file is removed and nothing appears under the final path (except if
  /// only the final directory fsync fails: then the complete log is in place and the error says so).
  Status Close();
  /// Drops the log: closes and removes the temporary file. Idempotent; later writes fail.
  void Abandon();

  const std::string& path() const { return path_; }
  /// The temporary file the log is written to until Close() renames it.
  const std::string& temp_path() const { return temp_path_; }
  uint64_t frames_written() const { return frames_; }
  /// Bytes handed to the writer so far (file header and chunks, including buffered ones).
  uint64_t bytes_written() const { return bytes_; }

 private:
  enum class State { kNeedHeader, kFrames, kClosed, kAbandoned };
  LogWriter(std::string path, std::string temp_path, std::string dir, int fd, const LogWriterConfig& config);
  Status CheckWritable(State expected) const;
  Status AppendMessage(ChunkType type, const google::protobuf::MessageLite& message);
  Status AppendRaw(const void* data, size_t n);
  Status WriteV(const void* a, size_t na, const void* b, size_t nb);
  Status Flush();
  Status Fail(Status status);

  std::string path_, temp_path_, dir_;
  int fd_ = -1;
  LogWriterConfig config_;
  State state_ = State::kNeedHeader;
  Status error_;  // sticky I/O error
  std::unique_ptr<unsigned char[]> buffer_;
  size_t buffered_ = 0;
  std::unique_ptr<unsigned char[]> scratch_;  // for chunks larger than the buffer
  size_t scratch_capacity_ = 0;
  uint64_t frames_ = 0;
  uint64_t bytes_ = 0;
};

}  // namespace hdmap::storage
