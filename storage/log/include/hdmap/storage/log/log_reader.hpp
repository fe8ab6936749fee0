/// @file log_reader.hpp
/// @brief LogReader: streams a drive log (log_format.hpp, docs/formats.md) from a file, a
/// std::istream (e.g. an upload being received) or a byte buffer, one chunk at a time.
///
/// It never holds more than one chunk: memory is the read buffer (LogReaderConfig::
/// read_buffer_bytes) plus the largest chunk payload seen, and that is bounded by max_chunk_bytes.
/// A length field the data does not back is never allocated in full: the payload buffer grows
/// only as bytes actually arrive.
///
/// Every defect is DATA_LOSS with its location, `<source>: chunk N at offset X: <what>`, where N
/// counts chunks from 0 (the header chunk; frame i is chunk i + 1 when no optional chunks are
/// present), X is the byte offset of the chunk's 16-byte header from the start of the log, and
/// <what> is one of `truncated (...)`, `crc mismatch (chunk header|payload)`, `oversized (...)`,
/// `unparsable DriveLogFrame`, `unknown chunk type ...`, `unexpected ... chunk`, `trailing data
/// after the end-of-log chunk`, `end chunk counts ...`. A log cut anywhere, even exactly between
/// two chunks, lacks its end chunk and is reported as truncated: a prefix is never a valid log.
/// After an error the reader stays failed and returns the same error.
///
/// Not thread-safe: one reader per thread (readers of the same file are independent).
///
/// @code
///   HDMAP_ASSIGN_OR_RETURN(auto reader, LogReader::Open(path));
///   HDMAP_ASSIGN_OR_RETURN(hdmap::v1::DriveLogHeader header, reader->ReadHeader());
///   hdmap::v1::DriveLogFrame frame;
///   for (;;) {
///     HDMAP_ASSIGN_OR_RETURN(bool more, reader->Next(&frame));
///     if (!more) break;   // clean end of log: every chunk checked, end chunk seen
///     Use(frame);
///   }
/// @endcode
#pragma once

#include <cstdint>
#include <iosfwd>
#include <memory>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"
#include "hdmap/logformat/log_format.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::storage {

struct LogReaderConfig {
  /// Largest chunk payload accepted; a bigger length field is DATA_LOSS "oversized" and is not
  /// allocated. <= 2 GiB - 1.
  uint64_t max_chunk_bytes = kDefaultMaxChunkBytes;
  /// Size of the read buffer (smaller if the source is known to be smaller); payloads at least
  /// this large are read straight into the chunk buffer.
  size_t read_buffer_bytes = 1 << 20;
  /// Name used in error messages; "" means the path (Open), "<stream>" or "<bytes>".
  std::string source_name;
};

/// Byte source behind a LogReader (a file descriptor, a std::istream or a buffer).
class LogByteSource {
 public:
  virtual ~LogByteSource() = default;
  /// Reads up to `n` bytes into `dst`; returns how many, 0 only at the end of the data.
  virtual Result<size_t> ReadSome(unsigned char* dst, size_t n) = 0;
  /// Total bytes if known (a regular file, a buffer), else 0; small logs then get a small buffer.
  virtual uint64_t SizeHint() const { return 0; }
};

class LogReader {
 public:
  /// Opens a log file and checks its file header. NOT_FOUND / PERMISSION_DENIED for the path;
  /// for the header: DATA_LOSS (truncated, CRC), INVALID_ARGUMENT (not a drive log: bad magic),
  /// UNIMPLEMENTED (a newer format version).
  static Result<std::unique_ptr<LogReader>> Open(const std::string& path, const LogReaderConfig& config = {});
  /// Reads a log from `in`, from its current position to its end. `in` must outlive the reader.
  static Result<std::unique_ptr<LogReader>> FromStream(std::istream* in, const LogReaderConfig& config = {});
  /// Reads a log held in memory; `bytes` must outlive the reader (it is not copied).
  static Result<std::unique_ptr<LogReader>> FromBytes(std::string_view bytes, const LogReaderConfig& config = {});
  /// Reads from any source (takes ownership).
  static Result<std::unique_ptr<LogReader>> FromSource(std::unique_ptr<LogByteSource> source,
                                                       const LogReaderConfig& config);

  ~LogReader();
  LogReader(const LogReader&) = delete;
  LogReader& operator=(const LogReader&) = delete;

  /// Reads chunk 0. Call once, first (FAILED_PRECONDITION otherwise).
  Result<hdmap::v1::DriveLogHeader> ReadHeader();
  /// Reads the next frame into `*frame` (replacing its contents) and returns true, or returns
  /// false at the verified end of the log (end chunk read, frame count matched, nothing after it;
  /// calling again keeps returning false). Optional chunks of unknown type are skipped.
  Result<bool> Next(hdmap::v1::DriveLogFrame* frame);

  uint64_t frames_read() const { return frames_; }
  /// Bytes consumed from the start of the log (the offset of the next chunk between calls).
  uint64_t offset() const { return offset_; }
  /// Index of the next chunk to be read.
  uint64_t chunk_index() const { return chunk_index_; }
  /// Capacity of the chunk buffer: the largest payload read so far, at most max_chunk_bytes.
  size_t chunk_buffer_bytes() const { return payload_capacity_; }

 private:
  LogReader(std::unique_ptr<LogByteSource> source, const LogReaderConfig& config, std::string name);
  Status ReadFileHeader();
  // Reads up to n bytes (fewer only at the end of data) through the read buffer.
  Result<size_t> ReadFully(unsigned char* dst, size_t n);
  // Reads the next chunk's header and payload into payload_ and checks both CRCs; sets *type,
  // *size and *chunk_offset (where the chunk starts). Does not advance chunk_index_.
  Status ReadChunk(uint32_t* type, uint32_t* size, uint64_t* chunk_offset);
  Status ChunkError(uint64_t chunk_offset, const std::string& what);
  Status Fail(Status status);

  std::unique_ptr<LogByteSource> source_;
  LogReaderConfig config_;
  std::string name_;
  std::unique_ptr<unsigned char[]> buffer_;
  size_t buffer_capacity_ = 0;
  size_t buffer_pos_ = 0, buffer_end_ = 0;
  std::unique_ptr<unsigned char[]> payload_;
  size_t payload_capacity_ = 0;
  uint64_t offset_ = 0;
  uint64_t chunk_index_ = 0;
  uint64_t frames_ = 0;
  bool header_read_ = false;
  bool at_end_ = false;
  Status error_;  // sticky
};

}  // namespace hdmap::storage
