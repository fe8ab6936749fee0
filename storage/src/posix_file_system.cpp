// The POSIX file layer: open/write/fdatasync/rename/fsync(dir), errno mapped to Status codes.
#include <dirent.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>

#include "hdmap/storage/file_system.hpp"

namespace hdmap::storage {
namespace {

Status ErrnoStatus(int err, std::string_view call, const std::string& path) {
  std::string msg = std::string(call) + "(" + path + "): " + std::strerror(err);
  switch (err) {
    case ENOENT:
      return Status::NotFound(std::move(msg));
    case EEXIST:
      return Status::AlreadyExists(std::move(msg));
    case ENOSPC:
    case EDQUOT:
    case EFBIG:
      return Status::ResourceExhausted(std::move(msg));
    case EACCES:
    case EPERM:
    case EROFS:
      return {StatusCode::kPermissionDenied, std::move(msg)};
    case EIO:
      return Status::DataLoss(std::move(msg));
    default:
      return Status::Internal(std::move(msg));
  }
}

// Closes a descriptor on scope exit (read paths; write paths report close errors).
struct FdGuard {
  int fd = -1;
  ~FdGuard() {
    if (fd >= 0) ::close(fd);
  }
};

class PosixWritableFile final : public WritableFile {
 public:
  PosixWritableFile(std::string path, int fd) : path_(std::move(path)), fd_(fd) {}
  ~PosixWritableFile() override {
    if (fd_ >= 0) ::close(fd_);
  }

  Status Append(std::string_view data) override {
    if (fd_ < 0) return Status::FailedPrecondition("write(" + path_ + "): file closed");
    while (!data.empty()) {
      const ssize_t n = ::write(fd_, data.data(), data.size());
      if (n < 0) {
        if (errno == EINTR) continue;
        return ErrnoStatus(errno, "write", path_);
      }
      data.remove_prefix(static_cast<size_t>(n));
    }
    return Status::Ok();
  }

  Status Sync() override {
    if (fd_ < 0) return Status::FailedPrecondition("fdatasync(" + path_ + "): file closed");
    while (::fdatasync(fd_) != 0) {
      if (errno != EINTR) return ErrnoStatus(errno, "fdatasync", path_);
    }
    return Status::Ok();
  }

  Status Close() override {
    if (fd_ < 0) return Status::Ok();
    const int fd = fd_;
    fd_ = -1;
    // close(2) must not be retried on EINTR on Linux (the descriptor is already released).
    if (::close(fd) != 0 && errno != EINTR) return ErrnoStatus(errno, "close", path_);
    return Status::Ok();
  }

  const std::string& path() const override { return path_; }

 private:
  std::string path_;
  int fd_;
};

class PosixFs final : public FileSystem {
 public:
  Result<std::unique_ptr<WritableFile>> OpenWritable(const std::string& path, OpenMode mode) override {
    int flags = O_WRONLY | O_CLOEXEC;
    switch (mode) {
      case OpenMode::kCreateExclusive:
        flags |= O_CREAT | O_EXCL;
        break;
      case OpenMode::kTruncate:
        flags |= O_CREAT | O_TRUNC;
        break;
      case OpenMode::kAppend:
        flags |= O_APPEND;
        break;
    }
    int fd;
    do {
      fd = ::open(path.c_str(), flags, 0644);
    } while (fd < 0 && errno == EINTR);
    if (fd < 0) return ErrnoStatus(errno, "open", path);
    return std::unique_ptr<WritableFile>(new PosixWritableFile(path, fd));
  }

  Status SyncDir(const std::string& dir) override {
    FdGuard g{::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC)};
    if (g.fd < 0) return ErrnoStatus(errno, "open", dir);
    while (::fsync(g.fd) != 0) {
      if (errno != EINTR) return ErrnoStatus(errno, "fsync", dir);
    }
    return Status::Ok();
  }

  Status Rename(const std::string& from, const std::string& to) override {
    if (::rename(from.c_str(), to.c_str()) != 0) return ErrnoStatus(errno, "rename", from + " -> " + to);
    return Status::Ok();
  }

  Status Remove(const std::string& path) override {
    if (::unlink(path.c_str()) != 0) return ErrnoStatus(errno, "unlink", path);
    return Status::Ok();
  }

  Status Touch(const std::string& path) override {
    if (::utimensat(AT_FDCWD, path.c_str(), nullptr, 0) != 0) return ErrnoStatus(errno, "utimensat", path);
    return Status::Ok();
  }

  Status Truncate(const std::string& path, uint64_t size) override {
    FdGuard g{::open(path.c_str(), O_WRONLY | O_CLOEXEC)};
    if (g.fd < 0) return ErrnoStatus(errno, "open", path);
    if (::ftruncate(g.fd, static_cast<off_t>(size)) != 0) return ErrnoStatus(errno, "ftruncate", path);
    while (::fdatasync(g.fd) != 0) {
      if (errno != EINTR) return ErrnoStatus(errno, "fdatasync", path);
    }
    return Status::Ok();
  }

  Status CreateDir(const std::string& path) override {
    if (::mkdir(path.c_str(), 0755) == 0) return Status::Ok();
    if (errno == EEXIST) {
      struct stat st;
      if (::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode)) return Status::Ok();
      return Status::FailedPrecondition("mkdir(" + path + "): exists and is not a directory");
    }
    return ErrnoStatus(errno, "mkdir", path);
  }

  Result<uint64_t> FileSize(const std::string& path) override {
    struct stat st;
    if (::stat(path.c_str(), &st) != 0) return ErrnoStatus(errno, "stat", path);
    if (!S_ISREG(st.st_mode)) return Status::FailedPrecondition("stat(" + path + "): not a regular file");
    return static_cast<uint64_t>(st.st_size);
  }

  Result<std::string> ReadRange(const std::string& path, uint64_t offset, uint64_t length) override {
    FdGuard g{::open(path.c_str(), O_RDONLY | O_CLOEXEC)};
    if (g.fd < 0) return ErrnoStatus(errno, "open", path);
    struct stat st;
    if (::fstat(g.fd, &st) != 0) return ErrnoStatus(errno, "fstat", path);
    const uint64_t size = static_cast<uint64_t>(st.st_size);
    if (offset >= size) return std::string();
    return ReadFd(g.fd, path, offset, std::min(length, size - offset));
  }

  Result<std::string> ReadFile(const std::string& path, uint64_t max_bytes) override {
    FdGuard g{::open(path.c_str(), O_RDONLY | O_CLOEXEC)};
    if (g.fd < 0) return ErrnoStatus(errno, "open", path);
    struct stat st;
    if (::fstat(g.fd, &st) != 0) return ErrnoStatus(errno, "fstat", path);
    if (static_cast<uint64_t>(st.st_size) > max_bytes) {
      return Status::ResourceExhausted("read(" + path + "): " + std::to_string(st.st_size) + " bytes exceed the " +
                                       std::to_string(max_bytes) + "-byte limit");
    }
    return ReadFd(g.fd, path, 0, static_cast<uint64_t>(st.st_size));
  }

  Result<std::vector<DirEntry>> ListDir(const std::string& dir) override {
    DIR* d = ::opendir(dir.c_str());
    if (d == nullptr) return ErrnoStatus(errno, "opendir", dir);
    std::vector<DirEntry> out;
    while (true) {
      errno = 0;
      struct dirent* e = ::readdir(d);
      if (e == nullptr) break;
      const std::string name = e->d_name;
      if (name == "." || name == "..") continue;
      struct stat st;
      if (::fstatat(::dirfd(d), e->d_name, &st, AT_SYMLINK_NOFOLLOW) != 0) continue;  // removed meanwhile
      DirEntry de;
      de.name = name;
      de.is_dir = S_ISDIR(st.st_mode);
      de.size = static_cast<uint64_t>(st.st_size);
      de.mtime_ns = static_cast<int64_t>(st.st_mtim.tv_sec) * 1'000'000'000 + st.st_mtim.tv_nsec;
      out.push_back(std::move(de));
    }
    const int err = errno;
    ::closedir(d);
    if (err != 0) return ErrnoStatus(err, "readdir", dir);
    std::sort(out.begin(), out.end(), [](const DirEntry& a, const DirEntry& b) { return a.name < b.name; });
    return out;
  }

 private:
  static Result<std::string> ReadFd(int fd, const std::string& path, uint64_t offset, uint64_t length) {
    std::string out;
    out.resize(length);
    uint64_t done = 0;
    while (done < length) {
      const ssize_t n = ::pread(fd, out.data() + done, length - done, static_cast<off_t>(offset + done));
      if (n < 0) {
        if (errno == EINTR) continue;
        return ErrnoStatus(errno, "pread", path);
      }
      if (n == 0) break;  // end of file
      done += static_cast<uint64_t>(n);
    }
    out.resize(done);
    return out;
  }
};

}  // namespace

std::shared_ptr<FileSystem> PosixFileSystem() {
  static const std::shared_ptr<FileSystem> fs = std::make_shared<PosixFs>();
  return fs;
}

Status WriteFileAtomically(FileSystem& fs, const std::string& path, std::string_view data) {
  const std::string tmp = path + ".tmp";
  auto opened = fs.OpenWritable(tmp, OpenMode::kTruncate);
  if (!opened.ok()) return opened.status();
  std::unique_ptr<WritableFile> f = std::move(opened).value();
  Status s = f->Append(data);
  if (s.ok()) s = f->Sync();
  Status closed = f->Close();
  if (s.ok()) s = closed;
  if (s.ok()) s = fs.Rename(tmp, path);
  if (!s.ok()) {
    (void)fs.Remove(tmp);
    return s;
  }
  const size_t slash = path.find_last_of('/');
  return fs.SyncDir(slash == std::string::npos ? std::string(".")
                                               : (slash == 0 ? std::string("/") : path.substr(0, slash)));
}

std::string JoinPath(std::string_view a, std::string_view b) {
  if (a.empty()) return std::string(b);
  std::string out(a);
  if (out.back() != '/') out.push_back('/');
  while (!b.empty() && b.front() == '/') b.remove_prefix(1);
  out.append(b);
  return out;
}

}  // namespace hdmap::storage
