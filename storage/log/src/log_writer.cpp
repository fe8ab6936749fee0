// LogWriter: buffered chunk writer with temp-file + rename publication (see log_writer.hpp).
#include "hdmap/storage/log/log_writer.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <sys/uio.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <vector>

namespace hdmap::storage {
namespace {

std::string Errno(int err) { return std::strerror(err); }

Status IoError(const std::string& what, int err) {
  std::string m = what + ": " + Errno(err);
  if (err == ENOSPC || err == EDQUOT) return Status::ResourceExhausted(std::move(m));
  if (err == EACCES || err == EPERM || err == EROFS) return {StatusCode::kPermissionDenied, std::move(m)};
  return Status::Internal(std::move(m));
}

// Renames without replacing an existing file: renameat2(RENAME_NOREPLACE), or link + unlink where
// the file system does not support the flag.
int RenameNoReplace(const char* from, const char* to) {
  if (renameat2(AT_FDCWD, from, AT_FDCWD, to, RENAME_NOREPLACE) == 0) return 0;
  if (errno != EINVAL && errno != ENOSYS) return -1;
  if (link(from, to) != 0) return -1;
  return unlink(from);
}

}  // namespace

Result<std::unique_ptr<LogWriter>> LogWriter::Open(const std::string& path, const LogWriterConfig& config) {
  if (config.max_chunk_bytes < kEndChunkPayloadBytes || config.max_chunk_bytes > kMaxChunkBytesLimit) {
    return Status::InvalidArgument("LogWriterConfig.max_chunk_bytes must be in [8, 2^31-1], got " +
                                   std::to_string(config.max_chunk_bytes));
  }
  if (config.buffer_bytes < 4096) return Status::InvalidArgument("LogWriterConfig.buffer_bytes must be >= 4096");
  const std::filesystem::path p(path);
  const std::string base = p.filename().string();
  if (path.empty() || base.empty() || base == "." || base == "..") {
    return Status::InvalidArgument("drive log path '" + path + "' does not name a file");
  }
  const std::string dir = p.has_parent_path() ? p.parent_path().string() : std::string(".");
  struct stat st {};
  if (stat(dir.c_str(), &st) != 0) {
    return errno == ENOENT ? Status::NotFound("directory '" + dir + "' of drive log '" + path + "' does not exist")
                           : IoError("stat '" + dir + "'", errno);
  }
  if (!S_ISDIR(st.st_mode)) return Status::InvalidArgument("'" + dir + "' is not a directory");
  if (!config.overwrite && lstat(path.c_str(), &st) == 0) {
    return Status::AlreadyExists("drive log '" + path + "' already exists");
  }
  std::string tmpl = (std::filesystem::path(dir) / ("." + base + ".tmp-XXXXXX")).string();
  std::vector<char> name(tmpl.begin(), tmpl.end());
  name.push_back('\0');
  const int fd = mkostemp(name.data(), O_CLOEXEC);
  if (fd < 0) return IoError("create temporary file '" + tmpl + "'", errno);
  std::string temp_path(name.data());
  if (fchmod(fd, config.file_mode) != 0) {
    const int err = errno;
    close(fd);
    unlink(temp_path.c_str());
    return IoError("chmod '" + temp_path + "'", err);
  }
  std::unique_ptr<LogWriter> w(new LogWriter(path, std::move(temp_path), dir, fd, config));
  const auto fh = EncodeFileHeader();
  HDMAP_RETURN_IF_ERROR(w->AppendRaw(fh.data(), fh.size()));
  return w;
}

LogWriter::LogWriter(std::string path, std::string temp_path, std::string dir, int fd, const LogWriterConfig& config)
    : path_(std::move(path)),
      temp_path_(std::move(temp_path)),
      dir_(std::move(dir)),
      fd_(fd),
      config_(config),
      buffer_(new unsigned char[config.buffer_bytes]) {}

LogWriter::~LogWriter() {
  if (state_ != State::kClosed) Abandon();
}

void LogWriter::Abandon() {
  if (fd_ >= 0) {
    close(fd_);
    fd_ = -1;
  }
  if (state_ != State::kClosed && state_ != State::kAbandoned) unlink(temp_path_.c_str());
  if (state_ != State::kClosed) state_ = State::kAbandoned;
}

Status LogWriter::Fail(Status status) {
  error_ = status;
  return status;
}

Status LogWriter::CheckWritable(State expected) const {
  if (!error_.ok()) return Status::FailedPrecondition("drive log writer failed earlier: " + error_.message());
  if (state_ == State::kClosed) return Status::FailedPrecondition("drive log writer is closed");
  if (state_ == State::kAbandoned) return Status::FailedPrecondition("drive log writer was abandoned");
  if (state_ != expected) {
    return Status::FailedPrecondition(expected == State::kFrames ? "WriteHeader must come before WriteFrame"
                                                                 : "the header was already written");
  }
  return Status::Ok();
}

Status LogWriter::WriteHeader(const hdmap::v1::DriveLogHeader& header) {
  HDMAP_RETURN_IF_ERROR(CheckWritable(State::kNeedHeader));
  HDMAP_RETURN_IF_ERROR(AppendMessage(ChunkType::kHeader, header));
  state_ = State::kFrames;
  return Status::Ok();
}

Status LogWriter::WriteFrame(const hdmap::v1::DriveLogFrame& frame) {
  HDMAP_RETURN_IF_ERROR(CheckWritable(State::kFrames));
  HDMAP_RETURN_IF_ERROR(AppendMessage(ChunkType::kFrame, frame));
  ++frames_;
  return Status::Ok();
}

Status LogWriter::AppendMessage(ChunkType type, const google::protobuf::MessageLite& message) {
  const size_t size = message.ByteSizeLong();  // also caches sizes for SerializeWithCachedSizesToArray
  if (size > config_.max_chunk_bytes) {
    return Status::InvalidArgument(std::string(type == ChunkType::kHeader ? "DriveLogHeader" : "DriveLogFrame") +
                                   " serializes to " + std::to_string(size) + " bytes, above max_chunk_bytes " +
                                   std::to_string(config_.max_chunk_bytes));
  }
  const size_t total = kChunkHeaderBytes + size;
  if (total <= config_.buffer_bytes) {
    // Serialize in place after the chunk header, then fill the header in.
    if (config_.buffer_bytes - buffered_ < total) HDMAP_RETURN_IF_ERROR(Flush());
    unsigned char* chunk = buffer_.get() + buffered_;
    message.SerializeWithCachedSizesToArray(chunk + kChunkHeaderBytes);
    const auto h = EncodeChunkHeader(static_cast<uint32_t>(size), static_cast<uint32_t>(type),
                                     Crc32(chunk + kChunkHeaderBytes, size));
    std::memcpy(chunk, h.data(), h.size());
    buffered_ += total;
    bytes_ += total;
    return Status::Ok();
  }
  if (scratch_capacity_ < size) {
    scratch_.reset(new unsigned char[size]);
    scratch_capacity_ = size;
  }
  message.SerializeWithCachedSizesToArray(scratch_.get());
  const auto h =
      EncodeChunkHeader(static_cast<uint32_t>(size), static_cast<uint32_t>(type), Crc32(scratch_.get(), size));
  HDMAP_RETURN_IF_ERROR(Flush());
  HDMAP_RETURN_IF_ERROR(WriteV(h.data(), h.size(), scratch_.get(), size));
  bytes_ += total;
  return Status::Ok();
}

Status LogWriter::AppendRaw(const void* data, size_t n) {
  if (config_.buffer_bytes - buffered_ < n) HDMAP_RETURN_IF_ERROR(Flush());
  if (n > config_.buffer_bytes) {
    HDMAP_RETURN_IF_ERROR(WriteV(data, n, nullptr, 0));
    bytes_ += n;
    return Status::Ok();
  }
  std::memcpy(buffer_.get() + buffered_, data, n);
  buffered_ += n;
  bytes_ += n;
  return Status::Ok();
}

Status LogWriter::Flush() {
  if (buffered_ == 0) return Status::Ok();
  const size_t n = buffered_;
  buffered_ = 0;
  return WriteV(buffer_.get(), n, nullptr, 0);
}

Status LogWriter::WriteV(const void* a, size_t na, const void* b, size_t nb) {
  iovec iov[2] = {{const_cast<void*>(a), na}, {const_cast<void*>(b), nb}};
  int cnt = nb > 0 ? 2 : 1;
  iovec* v = iov;
  while (cnt > 0) {
    const ssize_t w = writev(fd_, v, cnt);
    if (w < 0) {
      if (errno == EINTR) continue;
      return Fail(IoError("write '" + temp_path_ + "'", errno));
    }
    size_t done = static_cast<size_t>(w);
    while (cnt > 0 && done >= v->iov_len) {
      done -= v->iov_len;
      ++v;
      --cnt;
    }
    if (cnt > 0) {
      v->iov_base = static_cast<char*>(v->iov_base) + done;
      v->iov_len -= done;
    }
  }
  return Status::Ok();
}

Status LogWriter::Close() {
  if (state_ == State::kClosed) return Status::FailedPrecondition("drive log writer is already closed");
  if (state_ == State::kAbandoned) return Status::FailedPrecondition("drive log writer was abandoned");
  if (!error_.ok()) {
    const Status e = error_;
    Abandon();
    return Status(e.code(), "drive log '" + path_ + "' not written: " + e.message());
  }
  if (state_ == State::kNeedHeader) {
    Abandon();
    return Status::FailedPrecondition("drive log '" + path_ + "' not written: Close() before WriteHeader()");
  }
  unsigned char end[kEndChunkPayloadBytes];
  PutU64(frames_, end);
  const auto h =
      EncodeChunkHeader(kEndChunkPayloadBytes, static_cast<uint32_t>(ChunkType::kEnd), Crc32(end, sizeof(end)));
  Status s = AppendRaw(h.data(), h.size());
  if (s.ok()) s = AppendRaw(end, sizeof(end));
  if (s.ok()) s = Flush();
  if (s.ok() && config_.sync && fsync(fd_) != 0) s = IoError("fsync '" + temp_path_ + "'", errno);
  if (s.ok()) {
    const int fd = fd_;
    fd_ = -1;
    if (close(fd) != 0) s = IoError("close '" + temp_path_ + "'", errno);
  }
  if (s.ok()) {
    const int r = config_.overwrite ? std::rename(temp_path_.c_str(), path_.c_str())
                                    : RenameNoReplace(temp_path_.c_str(), path_.c_str());
    if (r != 0) {
      s = errno == EEXIST ? Status::AlreadyExists("drive log '" + path_ + "' appeared while writing; not replaced")
                          : IoError("rename '" + temp_path_ + "' to '" + path_ + "'", errno);
    }
  }
  if (!s.ok()) {
    Abandon();
    return s;
  }
  state_ = State::kClosed;
  if (config_.sync) {
    const int dfd = open(dir_.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd < 0) return IoError("drive log '" + path_ + "' is complete, but opening its directory to fsync", errno);
    const int r = fsync(dfd);
    const int err = errno;
    close(dfd);
    if (r != 0) return IoError("drive log '" + path_ + "' is complete, but fsync of its directory", err);
  }
  return Status::Ok();
}

}  // namespace hdmap::storage
