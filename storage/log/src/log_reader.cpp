// LogReader: chunk-by-chunk reading with bounded, data-backed allocation (see log_reader.hpp).
#include "hdmap/storage/log/log_reader.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <istream>

namespace hdmap::storage {
namespace {

// The chunk buffer grows by doubling from this step and only after the bytes already allocated
// have arrived, so a forged length costs at most about twice the bytes actually present.
constexpr size_t kPayloadGrowStep = 4u << 20;

class FdSource final : public LogByteSource {
 public:
  FdSource(int fd, std::string path, uint64_t size) : fd_(fd), path_(std::move(path)), size_(size) {}
  ~FdSource() override { close(fd_); }
  Result<size_t> ReadSome(unsigned char* dst, size_t n) override {
    for (;;) {
      const ssize_t r = read(fd_, dst, n);
      if (r >= 0) return static_cast<size_t>(r);
      if (errno == EINTR) continue;
      return Status::Internal("read '" + path_ + "': " + std::strerror(errno));
    }
  }
  uint64_t SizeHint() const override { return size_; }

 private:
  int fd_;
  std::string path_;
  uint64_t size_;
};

class StreamSource final : public LogByteSource {
 public:
  explicit StreamSource(std::istream* in) : in_(in) {}
  Result<size_t> ReadSome(unsigned char* dst, size_t n) override {
    in_->read(reinterpret_cast<char*>(dst), static_cast<std::streamsize>(n));
    if (in_->bad()) return Status::Internal("drive log stream: read error");
    return static_cast<size_t>(in_->gcount());
  }

 private:
  std::istream* in_;
};

class BytesSource final : public LogByteSource {
 public:
  explicit BytesSource(std::string_view bytes) : bytes_(bytes) {}
  Result<size_t> ReadSome(unsigned char* dst, size_t n) override {
    const size_t k = std::min(n, bytes_.size() - pos_);
    std::memcpy(dst, bytes_.data() + pos_, k);
    pos_ += k;
    return k;
  }
  uint64_t SizeHint() const override { return bytes_.size(); }

 private:
  std::string_view bytes_;
  size_t pos_ = 0;
};

Status CheckConfig(const LogReaderConfig& config) {
  if (config.max_chunk_bytes < kEndChunkPayloadBytes || config.max_chunk_bytes > kMaxChunkBytesLimit) {
    return Status::InvalidArgument("LogReaderConfig.max_chunk_bytes must be in [8, 2^31-1], got " +
                                   std::to_string(config.max_chunk_bytes));
  }
  if (config.read_buffer_bytes < 64) return Status::InvalidArgument("LogReaderConfig.read_buffer_bytes must be >= 64");
  return Status::Ok();
}

}  // namespace

Result<std::unique_ptr<LogReader>> LogReader::Open(const std::string& path, const LogReaderConfig& config) {
  HDMAP_RETURN_IF_ERROR(CheckConfig(config));
  const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    const int err = errno;
    const std::string m = "drive log '" + path + "': " + std::strerror(err);
    if (err == ENOENT || err == ENOTDIR) return Status::NotFound(m);
    if (err == EACCES || err == EPERM) return Status(StatusCode::kPermissionDenied, m);
    return Status::Internal(m);
  }
  struct stat st {};
  const bool have_stat = fstat(fd, &st) == 0;
  if (have_stat && S_ISDIR(st.st_mode)) {
    close(fd);
    return Status::InvalidArgument("drive log '" + path + "' is a directory");
  }
  posix_fadvise(fd, 0, 0, POSIX_FADV_SEQUENTIAL);  // a hint: larger kernel read-ahead
  const uint64_t size = have_stat && S_ISREG(st.st_mode) ? static_cast<uint64_t>(st.st_size) : 0;
  auto source = std::make_unique<FdSource>(fd, path, size);
  LogReaderConfig c = config;
  if (c.source_name.empty()) c.source_name = path;
  return FromSource(std::move(source), c);
}

Result<std::unique_ptr<LogReader>> LogReader::FromStream(std::istream* in, const LogReaderConfig& config) {
  if (in == nullptr) return Status::InvalidArgument("LogReader::FromStream: null stream");
  LogReaderConfig c = config;
  if (c.source_name.empty()) c.source_name = "<stream>";
  return FromSource(std::make_unique<StreamSource>(in), c);
}

Result<std::unique_ptr<LogReader>> LogReader::FromBytes(std::string_view bytes, const LogReaderConfig& config) {
  LogReaderConfig c = config;
  if (c.source_name.empty()) c.source_name = "<bytes>";
  return FromSource(std::make_unique<BytesSource>(bytes), c);
}

Result<std::unique_ptr<LogReader>> LogReader::FromSource(std::unique_ptr<LogByteSource> source,
                                                         const LogReaderConfig& config) {
  HDMAP_RETURN_IF_ERROR(CheckConfig(config));
  if (!source) return Status::InvalidArgument("LogReader::FromSource: null source");
  std::string name = config.source_name.empty() ? std::string("<source>") : config.source_name;
  std::unique_ptr<LogReader> r(new LogReader(std::move(source), config, std::move(name)));
  HDMAP_RETURN_IF_ERROR(r->ReadFileHeader());
  return r;
}

LogReader::LogReader(std::unique_ptr<LogByteSource> source, const LogReaderConfig& config, std::string name)
    : source_(std::move(source)), config_(config), name_(std::move(name)) {
  // A source known to be small gets a buffer of its size (plus one byte, so the end-of-data
  // probe after the end chunk needs no second buffer fill).
  const uint64_t hint = source_->SizeHint();
  buffer_capacity_ =
      hint > 0 ? static_cast<size_t>(std::min<uint64_t>(config.read_buffer_bytes, std::max<uint64_t>(hint + 1, 64)))
               : config.read_buffer_bytes;
  buffer_.reset(new unsigned char[buffer_capacity_]);
}

LogReader::~LogReader() = default;

Status LogReader::Fail(Status status) {
  error_ = status;
  return status;
}

Status LogReader::ChunkError(uint64_t chunk_offset, const std::string& what) {
  return Fail(Status::DataLoss(name_ + ": chunk " + std::to_string(chunk_index_) + " at offset " +
                               std::to_string(chunk_offset) + ": " + what));
}

Result<size_t> LogReader::ReadFully(unsigned char* dst, size_t n) {
  size_t got = 0;
  while (got < n) {
    if (buffer_pos_ < buffer_end_) {
      const size_t k = std::min(n - got, buffer_end_ - buffer_pos_);
      std::memcpy(dst + got, buffer_.get() + buffer_pos_, k);
      buffer_pos_ += k;
      got += k;
      continue;
    }
    const size_t want = n - got;
    if (want >= buffer_capacity_) {  // large reads bypass the buffer
      auto r = source_->ReadSome(dst + got, want);
      if (!r.ok()) return Fail(r.status().WithContext(name_ + ": at offset " + std::to_string(offset_ + got)));
      if (*r == 0) break;
      got += *r;
    } else {
      auto r = source_->ReadSome(buffer_.get(), buffer_capacity_);
      if (!r.ok()) return Fail(r.status().WithContext(name_ + ": at offset " + std::to_string(offset_ + got)));
      if (*r == 0) break;
      buffer_pos_ = 0;
      buffer_end_ = *r;
    }
  }
  offset_ += got;
  return got;
}

Status LogReader::ReadFileHeader() {
  unsigned char fh[kFileHeaderBytes];
  HDMAP_ASSIGN_OR_RETURN(const size_t n, ReadFully(fh, sizeof(fh)));
  const std::string where = name_ + ": file header at offset 0: ";
  // A wrong magic, even a partial one, means "not a drive log" rather than "damaged drive log".
  if (std::memcmp(fh, kLogMagic.data(), std::min(n, kLogMagic.size())) != 0) {
    return Fail(Status::InvalidArgument(where + "bad magic (not an hdmap drive log)"));
  }
  if (n < sizeof(fh)) {
    return Fail(Status::DataLoss(where + "truncated (" + std::to_string(n) + " of " + std::to_string(kFileHeaderBytes) +
                                 " bytes)"));
  }
  const Status s = DecodeFileHeader(fh);
  if (!s.ok()) return Fail(Status(s.code(), where + s.message()));
  return Status::Ok();
}

Status LogReader::ReadChunk(uint32_t* type, uint32_t* size, uint64_t* chunk_offset) {
  const uint64_t at = offset_;
  *chunk_offset = at;
  unsigned char hb[kChunkHeaderBytes];
  HDMAP_ASSIGN_OR_RETURN(const size_t n, ReadFully(hb, sizeof(hb)));
  if (n == 0) return ChunkError(at, "truncated (the log ends before its end-of-log chunk)");
  if (n < sizeof(hb)) {
    return ChunkError(at, "truncated (chunk header has " + std::to_string(n) + " of " +
                              std::to_string(kChunkHeaderBytes) + " bytes)");
  }
  auto h = DecodeChunkHeader(hb);
  if (!h.ok()) return ChunkError(at, h.status().message());
  const size_t len = h->payload_bytes;
  if (len > config_.max_chunk_bytes) {
    return ChunkError(at, "oversized (payload length " + std::to_string(len) + " above max_chunk_bytes " +
                              std::to_string(config_.max_chunk_bytes) + ")");
  }
  size_t got = 0;
  while (got < len) {
    if (payload_capacity_ < len && got == payload_capacity_) {
      const size_t cap = std::min(len, std::max(kPayloadGrowStep, 2 * payload_capacity_));
      std::unique_ptr<unsigned char[]> grown(new unsigned char[cap]);
      if (got > 0) std::memcpy(grown.get(), payload_.get(), got);
      payload_ = std::move(grown);
      payload_capacity_ = cap;
    }
    const size_t want = std::min(len, payload_capacity_) - got;
    HDMAP_ASSIGN_OR_RETURN(const size_t r, ReadFully(payload_.get() + got, want));
    got += r;
    if (r < want) break;
  }
  if (got < len) {
    return ChunkError(at, "truncated (payload has " + std::to_string(got) + " of " + std::to_string(len) + " bytes)");
  }
  if (Crc32(payload_.get(), len) != h->payload_crc) return ChunkError(at, "crc mismatch (payload)");
  *type = h->type;
  *size = static_cast<uint32_t>(len);
  return Status::Ok();
}

Result<hdmap::v1::DriveLogHeader> LogReader::ReadHeader() {
  if (!error_.ok()) return error_;
  if (header_read_) return Status::FailedPrecondition(name_ + ": ReadHeader() called twice");
  uint32_t type = 0, size = 0;
  uint64_t at = 0;
  HDMAP_RETURN_IF_ERROR(ReadChunk(&type, &size, &at));
  if (type != static_cast<uint32_t>(ChunkType::kHeader)) {
    return ChunkError(
        at, "unexpected chunk type " + std::to_string(type) + " (the first chunk must be the header, type 1)");
  }
  hdmap::v1::DriveLogHeader header;
  if (!header.ParseFromArray(payload_.get(), static_cast<int>(size)))
    return ChunkError(at, "unparsable DriveLogHeader");
  ++chunk_index_;
  header_read_ = true;
  return header;
}

Result<bool> LogReader::Next(hdmap::v1::DriveLogFrame* frame) {
  if (!error_.ok()) return error_;
  if (!header_read_) return Status::FailedPrecondition(name_ + ": ReadHeader() must come before Next()");
  if (at_end_) return false;
  for (;;) {
    uint32_t type = 0, size = 0;
    uint64_t at = 0;
    HDMAP_RETURN_IF_ERROR(ReadChunk(&type, &size, &at));
    switch (type) {
      case static_cast<uint32_t>(ChunkType::kFrame):
        if (!frame->ParseFromArray(payload_.get(), static_cast<int>(size))) {
          return ChunkError(at, "unparsable DriveLogFrame");
        }
        ++chunk_index_;
        ++frames_;
        return true;
      case static_cast<uint32_t>(ChunkType::kEnd): {
        if (size != kEndChunkPayloadBytes) {
          return ChunkError(at, "end chunk payload has " + std::to_string(size) + " bytes, expected " +
                                    std::to_string(kEndChunkPayloadBytes));
        }
        const uint64_t count = GetU64(payload_.get());
        if (count != frames_) {
          return ChunkError(
              at, "end chunk counts " + std::to_string(count) + " frames, the log has " + std::to_string(frames_));
        }
        ++chunk_index_;
        unsigned char extra = 0;
        const uint64_t after = offset_;
        HDMAP_ASSIGN_OR_RETURN(const size_t n, ReadFully(&extra, 1));
        if (n != 0) return ChunkError(after, "trailing data after the end-of-log chunk");
        at_end_ = true;
        return false;
      }
      case static_cast<uint32_t>(ChunkType::kHeader):
        return ChunkError(at, "unexpected second header chunk");
      default:
        if (type & kOptionalChunkBit) {  // a later writer's optional chunk: verified, skipped
          ++chunk_index_;
          continue;
        }
        return ChunkError(at, "unknown chunk type " + std::to_string(type));
    }
  }
}

}  // namespace hdmap::storage
