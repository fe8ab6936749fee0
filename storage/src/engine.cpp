#include "engine.hpp"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <map>
#include <system_error>
#include <thread>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/digest/sha256.hpp"
#include "postgres.hpp"
#include "schema.hpp"
#include "sqlite.hpp"

namespace hdmap::storage {
namespace {

int64_t SystemNowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string Hex16(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

bool IdChar(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
         c == '-' || c == ':';
}

}  // namespace

Status ValidateId(std::string_view field, std::string_view id) {
  if (id.empty() || id.size() > 128) {
    return Status::InvalidArgument(std::string(field) + ": must be 1-128 characters (got " + std::to_string(id.size()) +
                                   ")");
  }
  if (id.front() == '.') return Status::InvalidArgument(std::string(field) + ": must not start with '.'");
  for (char c : id) {
    if (!IdChar(c)) {
      return Status::InvalidArgument(std::string(field) + ": character '" + std::string(1, c) +
                                     "' not allowed (use [A-Za-z0-9_.:-])");
    }
  }
  return Status::Ok();
}

Status ValidateMapId(std::string_view id) {
  if (id.empty() || id.size() > 64) {
    return Status::InvalidArgument("map_id: must be 1-64 characters (got " + std::to_string(id.size()) + ")");
  }
  for (char c : id) {
    if (!IdChar(c) || c == ':') {
      return Status::InvalidArgument("map_id: character '" + std::string(1, c) + "' not allowed (use [A-Za-z0-9_.-])");
    }
  }
  return Status::Ok();
}

uint32_t ClampLimit(uint32_t limit) {
  if (limit == 0) return 100;
  return std::min<uint32_t>(limit, 10000);
}

Status ParallelFor(size_t n, int max_threads, bool stop_on_error, const std::function<Status(size_t)>& fn) {
  std::vector<Status> status(n);
  std::atomic<size_t> next{0};
  std::atomic<bool> failed{false};
  auto work = [&] {
    for (size_t i = next++; i < n; i = next++) {
      if (stop_on_error && failed.load()) continue;
      status[i] = fn(i);
      if (!status[i].ok()) failed = true;
    }
  };
  std::vector<std::thread> threads;
  const size_t extra = n == 0 ? 0 : std::min<size_t>(n, static_cast<size_t>(std::max(1, max_threads))) - 1;
  for (size_t t = 0; t < extra; ++t) {
    try {
      threads.emplace_back(work);
    } catch (const std::system_error&) {
      break;  // no more threads available: the ones running (and this one) do the rest
    }
  }
  work();
  for (std::thread& t : threads) t.join();
  for (Status& s : status) {
    if (!s.ok()) return s;
  }
  return Status::Ok();
}

class Engine::Feed final : public ChangeFeed {
 public:
  uint64_t Subscribe(std::function<void()> on_change) override {
    std::lock_guard<std::mutex> lock(mu_);
    subs_[++next_] = std::move(on_change);
    return next_;
  }
  void Unsubscribe(uint64_t id) override {
    std::lock_guard<std::mutex> lock(mu_);
    subs_.erase(id);
  }
  void Fire() {
    std::lock_guard<std::mutex> lock(mu_);  // callbacks do not block (ChangeFeed's contract)
    for (auto& [id, fn] : subs_) fn();
  }

 private:
  std::mutex mu_;
  uint64_t next_ = 0;                               // Guarded by mu_
  std::map<uint64_t, std::function<void()>> subs_;  // Guarded by mu_
};

Result<std::shared_ptr<Engine>> Engine::Open(const EmbeddedStoreConfig& config) {
  if (config.root.empty()) return Status::InvalidArgument("root: must name a directory");
  if (config.busy_timeout_ms < 0) return Status::InvalidArgument("busy_timeout_ms: must be >= 0");
  if (config.read_connections < 0 || config.read_connections > 64) {
    return Status::InvalidArgument("read_connections: must be in [0, 64]");
  }
  if (config.max_job_attempts < 1) return Status::InvalidArgument("max_job_attempts: must be >= 1");
  if (config.max_upload_bytes == 0) return Status::InvalidArgument("max_upload_bytes: must be > 0");
  if (config.max_blob_bytes == 0) return Status::InvalidArgument("max_blob_bytes: must be > 0");
  if (config.stale_tmp_ns < 0) return Status::InvalidArgument("stale_tmp_ns: must be >= 0");
  if (config.commit_threads < 1 || config.commit_threads > 64) {
    return Status::InvalidArgument("commit_threads: must be in [1, 64]");
  }

  std::shared_ptr<Engine> e(new Engine());
  e->config_ = config;
  e->feed_ = std::make_shared<Feed>();
  e->fs_ = config.fs ? config.fs : PosixFileSystem();
  e->clock_ = config.clock_ns ? config.clock_ns : std::function<int64_t()>(SystemNowNs);
  std::random_device rd;
  e->rng_.seed((static_cast<uint64_t>(rd()) << 32) ^ rd() ^ static_cast<uint64_t>(SystemNowNs()) ^
               (static_cast<uint64_t>(::getpid()) << 16));

  const std::string& root = config.root;
  e->blobs_dir_ = JoinPath(root, "blobs");
  e->tmp_dir_ = JoinPath(e->blobs_dir_, "tmp");
  e->uploads_dir_ = JoinPath(root, "uploads");
  e->logs_dir_ = JoinPath(root, "logs");
  FileSystem& fs = *e->fs_;
  auto mkdir = [&](const std::string& dir) -> Status {
    Status s = fs.CreateDir(dir);
    if (!s.ok()) return Status::Unavailable("cannot create store directory: " + s.message());
    return s;
  };
  HDMAP_RETURN_IF_ERROR(mkdir(root));
  for (const std::string* d : {&e->blobs_dir_, &e->tmp_dir_, &e->uploads_dir_, &e->logs_dir_}) {
    HDMAP_RETURN_IF_ERROR(mkdir(*d));
  }
  if (config.fsync) {
    HDMAP_RETURN_IF_ERROR(fs.SyncDir(e->blobs_dir_));
    HDMAP_RETURN_IF_ERROR(fs.SyncDir(root));
  }

  const int64_t now = e->Now();
  if (config.database_url.empty()) {
    sql::SqliteOptions o;
    o.path = JoinPath(root, "hdmap.db");
    o.fsync = config.fsync;
    o.busy_timeout_ms = config.busy_timeout_ms;
    o.read_connections = config.read_connections;
    HDMAP_ASSIGN_OR_RETURN(e->db_, sql::OpenSqlite(o));
    HDMAP_RETURN_IF_ERROR(e->db_->WithWriter([&](sql::Connection& c) { return MigrateSchema(c, now, nullptr); }));
  } else {
    sql::PostgresOptions o;
    o.conninfo = config.database_url;
    o.connections = config.database_connections;
    HDMAP_ASSIGN_OR_RETURN(e->db_, sql::OpenPostgres(o));
    HDMAP_RETURN_IF_ERROR(
        e->db_->WithWriter([&](sql::Connection& c) { return MigratePostgresSchema(c, now, nullptr); }));
    e->listener_ = std::make_unique<sql::PgListener>(o, "hdmap_changes", [feed = e->feed_] { feed->Fire(); });
  }
  HDMAP_RETURN_IF_ERROR(e->RemoveStaleTmp());
  if (!config.blobs_s3.bucket.empty()) HDMAP_RETURN_IF_ERROR(e->OpenS3());
  return e;
}

Status Engine::OpenS3() {
  const S3Config& c = config_.blobs_s3;
  for (char ch : c.prefix) {
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '/' || ch == '.' || ch == '_' || ch == '-')) {
      return Status::InvalidArgument("blobs_s3.prefix: character '" + std::string(1, ch) +
                                     "' not allowed (use [A-Za-z0-9/._-])");
    }
  }
  HDMAP_ASSIGN_OR_RETURN(s3::Client client, s3::Client::Create(c));
  Status st = client.CheckBucket();
  if (st.code() == StatusCode::kNotFound) {
    if (!c.create_bucket) {
      return Status::FailedPrecondition("blobs_s3: bucket '" + c.bucket + "' does not exist at " + c.endpoint +
                                        " (create it, or set create_bucket)");
    }
    st = client.CreateBucket();
  }
  HDMAP_RETURN_IF_ERROR(st.WithContext("blobs_s3"));
  s3_ = std::move(client);
  return Status::Ok();
}

std::string Engine::S3Key(const std::string& sha256) const {
  return config_.blobs_s3.prefix + "blobs/" + sha256.substr(0, 2) + "/" + sha256.substr(2);
}

Status Engine::RemoveStaleTmp() {
  HDMAP_ASSIGN_OR_RETURN(std::vector<DirEntry> entries, fs_->ListDir(tmp_dir_));
  const int64_t cutoff = Now() - config_.stale_tmp_ns;
  for (const DirEntry& d : entries) {
    if (!d.is_dir && d.mtime_ns < cutoff) (void)fs_->Remove(JoinPath(tmp_dir_, d.name));
  }
  return Status::Ok();
}

std::string Engine::NewId(std::string_view prefix) {
  std::lock_guard<std::mutex> lock(id_mu_);
  return std::string(prefix) + Hex16(rng_());
}

std::string Engine::BlobDir(const std::string& sha256) const { return JoinPath(blobs_dir_, sha256.substr(0, 2)); }

std::string Engine::BlobPath(const std::string& sha256) const { return JoinPath(BlobDir(sha256), sha256.substr(2)); }

std::string Engine::PartPath(const std::string& upload_id) const { return JoinPath(uploads_dir_, upload_id + ".part"); }

std::string Engine::LogFilePath(const std::string& log_id) const { return JoinPath(logs_dir_, log_id + ".hdlog"); }

Result<BlobRef> Engine::WriteBlob(std::string_view bytes, std::string content_hash) {
  BlobRef ref;
  ref.sha256 = digest::Sha256Hex(bytes);
  ref.content_hash = std::move(content_hash);
  ref.bytes = bytes.size();
  if (s3_) {
    HDMAP_RETURN_IF_ERROR(s3_->Put(S3Key(ref.sha256), bytes, ref.sha256).WithContext("blob " + ref.sha256));
    return ref;
  }
  const std::string path = BlobPath(ref.sha256);
  // Content addressing: an intact copy (an earlier commit, or a retried one) is reused. A copy
  // that does not match is rewritten, which also heals a damaged file.
  auto size = fs_->FileSize(path);
  if (size.ok() && *size == bytes.size()) {
    // Reused, it gets a fresh time: SweepOrphanBlobs spares files younger than its grace, so the
    // commit about to name it has that long to do so.
    auto existing = fs_->ReadFile(path, bytes.size());
    if (existing.ok() && *existing == bytes && fs_->Touch(path).ok()) return ref;
  }
  HDMAP_RETURN_IF_ERROR(EnsureBlobDir(ref.sha256));
  std::string tmp;
  {
    std::lock_guard<std::mutex> lock(id_mu_);
    tmp = JoinPath(tmp_dir_,
                   std::to_string(::getpid()) + "-" + std::to_string(++tmp_counter_) + "-" + Hex16(rng_()) + ".tmp");
  }
  auto opened = fs_->OpenWritable(tmp, OpenMode::kCreateExclusive);
  if (!opened.ok()) return opened.status().WithContext("blob " + ref.sha256);
  std::unique_ptr<WritableFile> f = std::move(opened).value();
  Status s = f->Append(bytes);
  if (s.ok() && config_.fsync) s = f->Sync();
  Status closed = f->Close();
  if (s.ok()) s = closed;
  if (s.ok()) s = fs_->Rename(tmp, path);
  if (!s.ok()) {
    (void)fs_->Remove(tmp);
    return s.WithContext("blob " + ref.sha256);
  }
  return ref;
}

Status Engine::EnsureBlobDir(const std::string& sha256) {
  // The fan-out directory is created on first use (a store that holds few blobs keeps few
  // directories). Its own entry in blobs/ must be durable before a blob renamed into it is
  // named by a commit: fsync blobs/ once per directory and process, whether or not this call
  // created it.
  const int index = std::stoi(sha256.substr(0, 2), nullptr, 16);
  if (blob_dir_ready_[index].load(std::memory_order_acquire)) return Status::Ok();
  HDMAP_RETURN_IF_ERROR(fs_->CreateDir(BlobDir(sha256)));
  if (config_.fsync) HDMAP_RETURN_IF_ERROR(fs_->SyncDir(blobs_dir_));
  blob_dir_ready_[index].store(true, std::memory_order_release);
  return Status::Ok();
}

Status Engine::SyncBlobDirs(const std::vector<BlobRef>& refs) {
  if (!config_.fsync || s3_) return Status::Ok();
  std::vector<std::string> dirs;
  for (const BlobRef& r : refs) dirs.push_back(r.sha256.substr(0, 2));
  std::sort(dirs.begin(), dirs.end());
  dirs.erase(std::unique(dirs.begin(), dirs.end()), dirs.end());
  return ParallelFor(dirs.size(), config_.commit_threads, true,
                     [&](size_t i) { return fs_->SyncDir(JoinPath(blobs_dir_, dirs[i])); });
}

namespace {

bool IsHex(std::string_view s) {
  return std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

}  // namespace

std::shared_ptr<ChangeFeed> Engine::changes() const { return feed_; }

Status Engine::WriteAnnounced(const std::function<Status(sql::Connection&)>& fn, bool row_locked) {
  auto body = [&](sql::Connection& c) -> Status {
    HDMAP_RETURN_IF_ERROR(fn(c));
    if (c.dialect() != sql::Dialect::kPostgres) return Status::Ok();
    return c.Exec("NOTIFY hdmap_changes");  // delivered when (and only if) the transaction commits
  };
  HDMAP_RETURN_IF_ERROR(row_locked ? db_->WriteRowLocked(body) : db_->Write(body));
  feed_->Fire();
  return Status::Ok();
}

Result<std::vector<Engine::StoredBlob>> Engine::ListBlobs() {
  std::vector<StoredBlob> out;
  if (s3_) {
    const std::string prefix = config_.blobs_s3.prefix + "blobs/";
    std::string after;
    while (true) {
      HDMAP_ASSIGN_OR_RETURN(s3::ListPage page, s3_->List(prefix, after));
      for (const s3::ObjectInfo& o : page.objects) {
        // <prefix>blobs/ab/cdef...: 2 + 1 + 62 characters after the prefix.
        const std::string rest = o.key.substr(prefix.size());
        if (rest.size() == 65 && rest[2] == '/' && IsHex(rest.substr(0, 2)) && IsHex(rest.substr(3))) {
          out.push_back({rest.substr(0, 2) + rest.substr(3), o.size, o.last_modified_ns});
        }
      }
      if (!page.truncated) break;
      after = page.objects.back().key;
    }
    return out;
  }
  HDMAP_ASSIGN_OR_RETURN(std::vector<DirEntry> dirs, fs_->ListDir(blobs_dir_));
  for (const DirEntry& d : dirs) {
    if (!d.is_dir || d.name.size() != 2 || !IsHex(d.name)) continue;  // tmp/ and strays
    HDMAP_ASSIGN_OR_RETURN(std::vector<DirEntry> files, fs_->ListDir(JoinPath(blobs_dir_, d.name)));
    for (const DirEntry& f : files) {
      if (f.is_dir || f.name.size() != 62 || !IsHex(f.name)) continue;
      out.push_back({d.name + f.name, f.size, f.mtime_ns});
    }
  }
  return out;
}

Result<std::map<std::string, int64_t>> Engine::BlobWrittenNs(const std::vector<std::string>& sha256s) {
  std::map<std::string, int64_t> out;
  if (s3_) {
    for (const std::string& sha : sha256s) {
      HDMAP_ASSIGN_OR_RETURN(std::optional<s3::ObjectInfo> o, s3_->Head(S3Key(sha)));
      if (o) out[sha] = o->last_modified_ns;
    }
    return out;
  }
  std::map<std::string, std::vector<std::string>> by_dir;  // "ab" -> the shas asked for in it
  for (const std::string& sha : sha256s) by_dir[sha.substr(0, 2)].push_back(sha);
  for (const auto& [dir, shas] : by_dir) {
    HDMAP_ASSIGN_OR_RETURN(std::vector<DirEntry> files, fs_->ListDir(BlobDir(shas.front())));
    std::map<std::string, int64_t> mtime;
    for (const DirEntry& f : files) mtime[dir + f.name] = f.mtime_ns;
    for (const std::string& sha : shas) {
      auto it = mtime.find(sha);
      if (it != mtime.end()) out[sha] = it->second;
    }
  }
  return out;
}

Status Engine::DeleteBlob(const std::string& sha256) {
  if (s3_) return s3_->Delete(S3Key(sha256));
  Status s = fs_->Remove(BlobPath(sha256));
  return s.code() == StatusCode::kNotFound ? Status::Ok() : s;
}

Status Engine::LockBlobs(sql::Connection& c, bool exclusive) {
  if (c.dialect() != sql::Dialect::kPostgres) return Status::Ok();
  // The key: the migration lock's ("HDMP") plus one.
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(exclusive ? "SELECT pg_advisory_xact_lock(?1)"
                                                          : "SELECT pg_advisory_xact_lock_shared(?1)"));
  return s.Bind(1, static_cast<int64_t>(kApplicationId) + 1).Run();
}

Result<std::string> Engine::ReadBlob(const std::string& sha256, uint64_t bytes, const std::string& content_hash) {
  const std::string path = s3_ ? "s3://" + config_.blobs_s3.bucket + "/" + S3Key(sha256) : BlobPath(sha256);
  auto data =
      s3_ ? s3_->Get(S3Key(sha256), std::max<uint64_t>(bytes, 1)) : fs_->ReadFile(path, std::max<uint64_t>(bytes, 1));
  if (!data.ok()) {
    if (data.status().code() == StatusCode::kNotFound) return Status::DataLoss("blob " + path + " is missing");
    if (data.status().code() == StatusCode::kResourceExhausted) {
      return Status::DataLoss("blob " + path + " is larger than its recorded " + std::to_string(bytes) + " bytes");
    }
    return data.status();
  }
  if (data->size() != bytes) {
    return Status::DataLoss("blob " + path + " has " + std::to_string(data->size()) + " bytes, recorded " +
                            std::to_string(bytes));
  }
  const std::string actual = codec::ContentHash(*data);
  if (actual != content_hash) {
    return Status::DataLoss("blob " + path + " is corrupt: content hash " + actual + ", recorded " + content_hash);
  }
  return std::move(data).value();
}

std::shared_ptr<std::mutex> Engine::UploadLock(const std::string& upload_id) {
  std::lock_guard<std::mutex> lock(locks_mu_);
  auto& weak = upload_locks_[upload_id];
  std::shared_ptr<std::mutex> m = weak.lock();
  if (!m) {
    m = std::make_shared<std::mutex>();
    weak = m;
  }
  if (upload_locks_.size() > 1024) {
    for (auto it = upload_locks_.begin(); it != upload_locks_.end();) {
      it = it->second.expired() ? upload_locks_.erase(it) : std::next(it);
    }
  }
  return m;
}

}  // namespace hdmap::storage
