// SqliteLogStore: resumable, durable drive-log uploads.
//
// Invariant (what makes a crash at any point safe): the part file of an open upload always holds
// at least `durable_offset` bytes, and those bytes are the acknowledged ones. durable_offset only
// grows after the new bytes are fdatasync'd; it only shrinks (reset after a hash mismatch) before
// the file is cut. Bytes beyond durable_offset were never acknowledged and are cut off before the
// next append, so a torn or partial write is never mistaken for data.
#include <algorithm>
#include <cctype>

#include "engine.hpp"
#include "hdmap/digest/sha256.hpp"
#include "store_factories.hpp"

namespace hdmap::storage {
namespace {

constexpr uint64_t kHashReadBytes = 4u << 20;

constexpr const char* kUploadSelect =
    "SELECT upload_id, log_id, vehicle_id, map_id, size_bytes, sha256, state, durable_offset, job_id, created_ns, "
    "updated_ns FROM uploads ";

UploadInfo ReadUploadRow(const sql::Stmt& s) {
  UploadInfo u;
  u.upload_id = s.Text(0);
  u.request.log_id = s.Text(1);
  u.request.vehicle_id = s.Text(2);
  u.request.map_id = s.Text(3);
  u.request.size_bytes = s.UInt(4);
  u.request.sha256_hex = s.Text(5);
  u.state = static_cast<UploadState>(s.Int(6));
  u.durable_offset = s.UInt(7);
  u.job_id = s.Text(8);
  u.created_ns = s.Int(9);
  u.updated_ns = s.Int(10);
  return u;
}

Result<UploadInfo> LoadUpload(sql::Connection& c, const std::string& upload_id) {
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kUploadSelect) + "WHERE upload_id = ?1"));
  HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, upload_id).Step());
  if (!row) return Status::NotFound("upload '" + upload_id + "' not found");
  return ReadUploadRow(s);
}

const char* UploadStateName(UploadState s) {
  switch (s) {
    case UploadState::kOpen:
      return "open";
    case UploadState::kCommitted:
      return "committed";
    case UploadState::kExpired:
      return "expired";
  }
  return "unknown";
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

class SqliteLogStore final : public LogStore {
 public:
  explicit SqliteLogStore(std::shared_ptr<Engine> e) : e_(std::move(e)) {}

  Result<UploadInfo> BeginUpload(const UploadRequest& request) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("log_id", request.log_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("vehicle_id", request.vehicle_id));
    HDMAP_RETURN_IF_ERROR(ValidateMapId(request.map_id));
    if (request.size_bytes == 0) return Status::InvalidArgument("size_bytes: must be > 0");
    if (request.size_bytes > e_->config().max_upload_bytes) {
      return Status::InvalidArgument("size_bytes: " + std::to_string(request.size_bytes) + " exceeds the limit of " +
                                     std::to_string(e_->config().max_upload_bytes));
    }
    if (!digest::IsSha256Hex(request.sha256_hex)) return Status::InvalidArgument("sha256_hex: must be 64 hex digits");
    const std::string sha = Lower(request.sha256_hex);
    const int64_t now = e_->Now();
    const std::string new_id = e_->NewId("up-");
    UploadInfo info;
    HDMAP_RETURN_IF_ERROR(e_->db().Write([&](sql::Connection& c) -> Status {
      info = UploadInfo{};  // a transaction run again must not see the rolled-back attempt's upload
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM maps WHERE map_id = ?1"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, request.map_id).Step());
        if (!row) return Status::NotFound("map '" + request.map_id + "' not found");
      }
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT l.sha256, l.upload_id, u.job_id FROM logs l JOIN "
                                                      "uploads u ON u.upload_id = l.upload_id WHERE l.log_id = ?1"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, request.log_id).Step());
        if (row) {
          if (s.Text(0) != sha) {
            return Status::FailedPrecondition("log '" + request.log_id +
                                              "' was already uploaded with another sha256 (" + s.Text(0) + ")");
          }
          const std::string job = s.Text(2);
          return Status::AlreadyExists("log '" + request.log_id + "' (sha256 " + sha + ") was already uploaded as " +
                                       s.Text(1) + (job.empty() ? "; its job is not recorded yet" : "; job " + job));
        }
      }
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kUploadSelect) + "WHERE log_id = ?1 AND state = 0"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, request.log_id).Step());
        if (row) {
          info = ReadUploadRow(s);
          if (info.request.sha256_hex != sha || info.request.size_bytes != request.size_bytes) {
            return Status::FailedPrecondition("log '" + request.log_id + "' has an open upload " + info.upload_id +
                                              " with another sha256 or size (it expires when abandoned)");
          }
        }
      }
      if (!info.upload_id.empty()) {  // resume: refresh the expiry clock
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("UPDATE uploads SET updated_ns = ?2 WHERE upload_id = ?1"));
        HDMAP_RETURN_IF_ERROR(s.Bind(1, info.upload_id).Bind(2, now).Run());
        info.updated_ns = now;
        return Status::Ok();
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("INSERT INTO uploads(upload_id, log_id, vehicle_id, map_id, size_bytes, sha256, "
                                       "state, durable_offset, created_ns, updated_ns) "
                                       "VALUES (?1, ?2, ?3, ?4, ?5, ?6, 0, 0, ?7, ?7)"));
      HDMAP_RETURN_IF_ERROR(s.Bind(1, new_id)
                                .Bind(2, request.log_id)
                                .Bind(3, request.vehicle_id)
                                .Bind(4, request.map_id)
                                .Bind(5, request.size_bytes)
                                .Bind(6, sha)
                                .Bind(7, now)
                                .Run());
      HDMAP_ASSIGN_OR_RETURN(info, LoadUpload(c, new_id));
      return Status::Ok();
    }));
    // The part file and its directory entry are durable before the upload id is handed out.
    auto lock = e_->UploadLock(info.upload_id);
    std::lock_guard<std::mutex> guard(*lock);
    HDMAP_ASSIGN_OR_RETURN(UploadInfo current, Load(info.upload_id));
    if (current.state == UploadState::kOpen) HDMAP_RETURN_IF_ERROR(PreparePart(current));
    return current;
  }

  Result<uint64_t> AppendChunk(const std::string& upload_id, uint64_t offset, std::string_view data) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("upload_id", upload_id));
    auto lock = e_->UploadLock(upload_id);
    std::lock_guard<std::mutex> guard(*lock);
    HDMAP_ASSIGN_OR_RETURN(UploadInfo info, Load(upload_id));
    if (info.state != UploadState::kOpen) {
      return Status::FailedPrecondition("upload " + upload_id + " is " + UploadStateName(info.state));
    }
    const uint64_t durable = info.durable_offset, size = info.request.size_bytes;
    if (offset > durable) {
      return Status::FailedPrecondition("upload " + upload_id + ": offset " + std::to_string(offset) +
                                        " leaves a gap; the durable offset is " + std::to_string(durable));
    }
    if (data.size() > size || offset > size - data.size()) {
      return Status::FailedPrecondition("upload " + upload_id + ": chunk [" + std::to_string(offset) + ", " +
                                        std::to_string(offset + data.size()) + ") goes beyond the announced size " +
                                        std::to_string(size));
    }
    const uint64_t end = offset + data.size();
    HDMAP_RETURN_IF_ERROR(PreparePart(info));
    const std::string part = e_->PartPath(upload_id);
    // A retried chunk: the part already stored must be byte-identical.
    const uint64_t overlap = std::min(end, durable) - offset;
    if (overlap > 0) {
      HDMAP_ASSIGN_OR_RETURN(std::string stored, e_->fs().ReadRange(part, offset, overlap));
      if (stored.size() != overlap || std::string_view(stored) != data.substr(0, overlap)) {
        return Status::FailedPrecondition("upload " + upload_id + ": bytes at offset " + std::to_string(offset) +
                                          " differ from the ones already stored");
      }
    }
    if (end <= durable) return durable;
    Status s = AppendDurably(part, data.substr(overlap));
    if (!s.ok()) {
      // Nothing acknowledged is touched: cut what this attempt may have added (best effort: the
      // next append cuts it anyway).
      (void)e_->fs().Truncate(part, durable);
      return s.WithContext("upload " + upload_id);
    }
    const int64_t now = e_->Now();
    HDMAP_RETURN_IF_ERROR(e_->db().Write([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt st, c.Prepare("UPDATE uploads SET durable_offset = ?3, updated_ns = ?4 "
                                                     "WHERE upload_id = ?1 AND state = 0 AND durable_offset = ?2"));
      HDMAP_RETURN_IF_ERROR(st.Bind(1, upload_id).Bind(2, durable).Bind(3, end).Bind(4, now).Run());
      if (c.Changes() != 1) return AbortedError("upload " + upload_id + " changed concurrently");
      return Status::Ok();
    }));
    return end;
  }

  Result<UploadInfo> GetUpload(const std::string& upload_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("upload_id", upload_id));
    return Load(upload_id);
  }

  Result<UploadInfo> CommitUpload(const std::string& upload_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("upload_id", upload_id));
    auto lock = e_->UploadLock(upload_id);
    std::lock_guard<std::mutex> guard(*lock);
    HDMAP_ASSIGN_OR_RETURN(UploadInfo info, Load(upload_id));
    if (info.state == UploadState::kCommitted) return info;
    if (info.state != UploadState::kOpen) return Status::FailedPrecondition("upload " + upload_id + " is expired");
    const uint64_t size = info.request.size_bytes;
    if (info.durable_offset != size) {
      return Status::FailedPrecondition("upload " + upload_id +
                                        " is incomplete: " + std::to_string(info.durable_offset) + " of " +
                                        std::to_string(size) + " bytes received");
    }
    HDMAP_RETURN_IF_ERROR(PreparePart(info));
    const std::string part = e_->PartPath(upload_id);
    // Verify what is stored, not what was received: the hash is read back from the file.
    digest::Sha256 h;
    uint64_t done = 0;
    while (done < size) {
      HDMAP_ASSIGN_OR_RETURN(std::string chunk, e_->fs().ReadRange(part, done, std::min(kHashReadBytes, size - done)));
      if (chunk.empty()) break;
      h.Update(chunk);
      done += chunk.size();
    }
    if (done != size) {
      return Status::DataLoss("upload " + upload_id + ": part file ends at " + std::to_string(done) + " of " +
                              std::to_string(size) + " bytes");
    }
    const std::string actual = h.FinalHex();
    const int64_t now = e_->Now();
    if (actual != info.request.sha256_hex) {
      // Reset (metadata first, then the file: the part file never holds fewer bytes than
      // durable_offset) so the client can send the log again from offset 0.
      HDMAP_RETURN_IF_ERROR(e_->db().Write([&](sql::Connection& c) -> Status {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("UPDATE uploads SET durable_offset = 0, checkpoint = ?3, "
                                                      "checkpoint_offset = 0, updated_ns = ?2 "
                                                      "WHERE upload_id = ?1 AND state = 0"));
        return s.Bind(1, upload_id).Bind(2, now).BindBlob(3, {}).Run();
      }));
      (void)e_->fs().Truncate(part, 0);
      return Status::DataLoss("upload " + upload_id + ": sha256 of the received bytes is " + actual + ", announced " +
                              info.request.sha256_hex + "; the upload is reset to offset 0, send it again");
    }
    const std::string log_path = e_->LogFilePath(info.request.log_id);
    HDMAP_RETURN_IF_ERROR(e_->fs().Rename(part, log_path).WithContext("upload " + upload_id));
    if (e_->config().fsync) {
      HDMAP_RETURN_IF_ERROR(e_->fs().SyncDir(e_->logs_dir()));
      HDMAP_RETURN_IF_ERROR(e_->fs().SyncDir(e_->uploads_dir()));
    }
    HDMAP_RETURN_IF_ERROR(e_->db().Write([&](sql::Connection& c) -> Status {
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT upload_id FROM logs WHERE log_id = ?1"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, info.request.log_id).Step());
        if (row) {
          return Status::AlreadyExists("log '" + info.request.log_id + "' was already committed as upload " +
                                       s.Text(0));
        }
      }
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                               c.Prepare("INSERT INTO logs(log_id, sha256, size_bytes, upload_id, vehicle_id, map_id, "
                                         "committed_ns) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)"));
        HDMAP_RETURN_IF_ERROR(s.Bind(1, info.request.log_id)
                                  .Bind(2, info.request.sha256_hex)
                                  .Bind(3, size)
                                  .Bind(4, upload_id)
                                  .Bind(5, info.request.vehicle_id)
                                  .Bind(6, info.request.map_id)
                                  .Bind(7, now)
                                  .Run());
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("UPDATE uploads SET state = 1, checkpoint = ?3, checkpoint_offset = 0, "
                                       "updated_ns = ?2 WHERE upload_id = ?1"));
      HDMAP_RETURN_IF_ERROR(s.Bind(1, upload_id).Bind(2, now).BindBlob(3, {}).Run());
      HDMAP_ASSIGN_OR_RETURN(info, LoadUpload(c, upload_id));
      return Status::Ok();
    }));
    return info;
  }

  Status SetUploadJob(const std::string& upload_id, const std::string& job_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("upload_id", upload_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    const int64_t now = e_->Now();
    return e_->db().Write([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(UploadInfo info, LoadUpload(c, upload_id));
      if (info.state != UploadState::kCommitted) {
        return Status::FailedPrecondition("upload " + upload_id + " is " + UploadStateName(info.state) +
                                          ", not committed");
      }
      if (info.job_id == job_id) return Status::Ok();
      if (!info.job_id.empty()) {
        return Status::FailedPrecondition("upload " + upload_id + " already has job " + info.job_id);
      }
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM jobs WHERE job_id = ?1"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, job_id).Step());
        if (!row) return Status::NotFound("job '" + job_id + "' not found");
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("UPDATE uploads SET job_id = ?2, updated_ns = ?3 WHERE upload_id = ?1"));
      return s.Bind(1, upload_id).Bind(2, job_id).Bind(3, now).Run();
    });
  }

  Result<std::string> LogPath(const std::string& log_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("log_id", log_id));
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM logs WHERE log_id = ?1"));
      HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, log_id).Step());
      if (!row) return Status::NotFound("log '" + log_id + "' has no committed upload");
      return Status::Ok();
    }));
    return e_->LogFilePath(log_id);
  }

  Status SaveUploadCheckpoint(const std::string& upload_id, const UploadCheckpoint& checkpoint) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("upload_id", upload_id));
    if (checkpoint.state.size() > kMaxUploadCheckpointBytes) {
      return Status::InvalidArgument("upload checkpoint of " + std::to_string(checkpoint.state.size()) +
                                     " bytes (at most " + std::to_string(kMaxUploadCheckpointBytes) + ")");
    }
    // Not under the upload lock, and not touching updated_ns: a checkpoint is bookkeeping of the
    // validator, not upload activity. Read and write in one transaction, so the offset is
    // checked against the durable offset it is stored with (and the CHECK constraint holds).
    return e_->db().Write([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(UploadInfo info, LoadUpload(c, upload_id));
      if (info.state != UploadState::kOpen) {
        return Status::FailedPrecondition("upload " + upload_id + " is " + UploadStateName(info.state) + ", not open");
      }
      if (checkpoint.offset > info.durable_offset) {
        return Status::FailedPrecondition("upload " + upload_id + ": checkpoint at offset " +
                                          std::to_string(checkpoint.offset) + " is beyond the durable offset " +
                                          std::to_string(info.durable_offset));
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt st, c.Prepare("UPDATE uploads SET checkpoint = ?2, checkpoint_offset = ?3 "
                                                     "WHERE upload_id = ?1 AND state = 0"));
      return st.Bind(1, upload_id).BindBlob(2, checkpoint.state).Bind(3, checkpoint.offset).Run();
    });
  }

  Result<UploadCheckpoint> LoadUploadCheckpoint(const std::string& upload_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("upload_id", upload_id));
    UploadCheckpoint out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("SELECT checkpoint_offset, checkpoint FROM uploads WHERE upload_id = ?1"));
      HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, upload_id).Step());
      if (!row) return Status::NotFound("upload '" + upload_id + "' not found");
      out.offset = s.UInt(0);
      out.state = s.Blob(1);
      return Status::Ok();
    }));
    return out;
  }

  Result<size_t> ExpireUploads(int64_t older_than_ns) override {
    std::vector<std::string> candidates;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("SELECT upload_id FROM uploads WHERE state = 0 AND updated_ns < ?1"));
      s.Bind(1, older_than_ns);
      while (true) {
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) break;
        candidates.push_back(s.Text(0));
      }
      return Status::Ok();
    }));
    size_t expired = 0;
    bool removed = false;
    const int64_t now = e_->Now();
    for (const std::string& id : candidates) {
      auto lock = e_->UploadLock(id);
      std::lock_guard<std::mutex> guard(*lock);
      bool changed = false;
      HDMAP_RETURN_IF_ERROR(e_->db().Write([&](sql::Connection& c) -> Status {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                               c.Prepare("UPDATE uploads SET state = 2, checkpoint = ?4, checkpoint_offset = 0, "
                                         "updated_ns = ?3 WHERE upload_id = ?1 AND state = 0 AND "
                                         "updated_ns < ?2"));
        HDMAP_RETURN_IF_ERROR(s.Bind(1, id).Bind(2, older_than_ns).Bind(3, now).BindBlob(4, {}).Run());
        changed = c.Changes() == 1;
        return Status::Ok();
      }));
      if (!changed) continue;  // touched meanwhile
      ++expired;
      Status s = e_->fs().Remove(e_->PartPath(id));
      if (!s.ok() && s.code() != StatusCode::kNotFound) return s;
      removed = removed || s.ok();
    }
    // Stray part files (an expiry or commit interrupted before its removal), by age.
    std::vector<std::string> open_ids;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT upload_id FROM uploads WHERE state = 0"));
      while (true) {
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) break;
        open_ids.push_back(s.Text(0));
      }
      return Status::Ok();
    }));
    std::sort(open_ids.begin(), open_ids.end());
    HDMAP_ASSIGN_OR_RETURN(std::vector<DirEntry> entries, e_->fs().ListDir(e_->uploads_dir()));
    const std::string kSuffix = ".part";
    for (const DirEntry& d : entries) {
      if (d.is_dir || d.name.size() <= kSuffix.size() || d.mtime_ns >= older_than_ns) continue;
      if (d.name.compare(d.name.size() - kSuffix.size(), kSuffix.size(), kSuffix) != 0) continue;
      const std::string id = d.name.substr(0, d.name.size() - kSuffix.size());
      if (std::binary_search(open_ids.begin(), open_ids.end(), id)) continue;
      if (e_->fs().Remove(JoinPath(e_->uploads_dir(), d.name)).ok()) removed = true;
    }
    if (removed && e_->config().fsync) HDMAP_RETURN_IF_ERROR(e_->fs().SyncDir(e_->uploads_dir()));
    return expired;
  }

 private:
  Result<UploadInfo> Load(const std::string& upload_id) {
    UploadInfo info;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(info, LoadUpload(c, upload_id));
      return Status::Ok();
    }));
    return info;
  }

  // Appends and makes the bytes durable before returning.
  Status AppendDurably(const std::string& path, std::string_view data) {
    HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<WritableFile> f, e_->fs().OpenWritable(path, OpenMode::kAppend));
    Status s = f->Append(data);
    if (s.ok() && e_->config().fsync) s = f->Sync();
    Status closed = f->Close();
    return s.ok() ? closed : s;
  }

  // Brings the part file of an open upload to exactly `durable_offset` bytes (caller holds the
  // upload's lock): creates it (durably) for a new upload, undoes the rename of an interrupted
  // CommitUpload, and cuts an unacknowledged tail.
  Status PreparePart(const UploadInfo& info) {
    FileSystem& fs = e_->fs();
    const bool sync = e_->config().fsync;
    const std::string part = e_->PartPath(info.upload_id);
    const uint64_t durable = info.durable_offset;
    auto size = fs.FileSize(part);
    if (!size.ok()) {
      if (size.status().code() != StatusCode::kNotFound) return size.status();
      const std::string log_path = e_->LogFilePath(info.request.log_id);
      auto log_size = fs.FileSize(log_path);
      if (durable == info.request.size_bytes && log_size.ok() && *log_size == durable) {
        HDMAP_RETURN_IF_ERROR(fs.Rename(log_path, part));
        if (sync) {
          HDMAP_RETURN_IF_ERROR(fs.SyncDir(e_->uploads_dir()));
          HDMAP_RETURN_IF_ERROR(fs.SyncDir(e_->logs_dir()));
        }
        size = *log_size;
      } else if (durable == 0) {
        HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<WritableFile> f, fs.OpenWritable(part, OpenMode::kTruncate));
        if (sync) HDMAP_RETURN_IF_ERROR(f->Sync());
        HDMAP_RETURN_IF_ERROR(f->Close());
        if (sync) HDMAP_RETURN_IF_ERROR(fs.SyncDir(e_->uploads_dir()));
        size = uint64_t{0};
      } else {
        return Status::DataLoss("upload " + info.upload_id + ": its part file is missing (" + std::to_string(durable) +
                                " acknowledged bytes)");
      }
    }
    if (*size > durable) {
      HDMAP_RETURN_IF_ERROR(fs.Truncate(part, durable));
    } else if (*size < durable) {
      return Status::DataLoss("upload " + info.upload_id + ": part file has " + std::to_string(*size) + " bytes, " +
                              std::to_string(durable) + " were acknowledged");
    }
    return Status::Ok();
  }

  std::shared_ptr<Engine> e_;
};

}  // namespace

std::shared_ptr<LogStore> NewSqliteLogStore(std::shared_ptr<Engine> engine) {
  return std::make_shared<SqliteLogStore>(std::move(engine));
}

}  // namespace hdmap::storage
