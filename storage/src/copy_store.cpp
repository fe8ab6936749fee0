// CopyStore: one store's whole contents into another, empty one (hdmapd migrate-store).
#include <map>
#include <vector>

#include "engine.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::storage {
namespace {

// Tables in foreign-key order. schema_version is each store's own.
constexpr const char* kTables[] = {"maps", "blobs", "applied_jobs", "tile_versions", "uploads",
                                   "logs", "jobs",  "reports",      "regions",       "report_regions"};

struct Value {
  sql::ValueKind kind = sql::ValueKind::kNull;
  int64_t i = 0;
  double d = 0.0;
  std::string s;
};

struct Table {
  std::string name;
  std::vector<std::string> columns;
  std::vector<std::vector<Value>> rows;
};

Status ReadTable(sql::Connection& c, const char* name, Table* t) {
  t->name = name;
  // jobs: their insertion order is the queue order (SQLite's rowid, PostgreSQL's serial).
  const std::string order = std::string(name) == "jobs" ? " ORDER BY created_ns, rowid" : "";
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT * FROM " + std::string(name) + order));
  std::vector<int> keep;
  while (true) {
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    if (t->columns.empty()) {
      for (int i = 0; i < s.Columns(); ++i) {
        if (s.ColumnName(i) == "rowid") continue;  // PostgreSQL's jobs.rowid: the destination numbers its own
        keep.push_back(i);
        t->columns.push_back(s.ColumnName(i));
      }
    }
    std::vector<Value> values;
    values.reserve(keep.size());
    for (int i : keep) {
      Value v;
      v.kind = s.Kind(i);
      switch (v.kind) {
        case sql::ValueKind::kInt:
          v.i = s.Int(i);
          break;
        case sql::ValueKind::kDouble:
          v.d = s.Double(i);
          break;
        case sql::ValueKind::kText:
          v.s = s.Text(i);
          break;
        case sql::ValueKind::kBlob:
          v.s = s.Blob(i);
          break;
        case sql::ValueKind::kNull:
          break;
      }
      values.push_back(std::move(v));
    }
    t->rows.push_back(std::move(values));
  }
  return Status::Ok();
}

Status WriteTable(sql::Connection& c, const Table& t) {
  if (t.rows.empty()) return Status::Ok();
  std::string cols, params;
  for (size_t i = 0; i < t.columns.size(); ++i) {
    cols += (i ? ", " : "") + t.columns[i];
    params += (i ? ", ?" : "?") + std::to_string(i + 1);
  }
  const std::string sql = "INSERT INTO " + t.name + "(" + cols + ") VALUES (" + params + ")";
  for (const auto& row : t.rows) {
    HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(sql));
    for (size_t i = 0; i < row.size(); ++i) {
      const int p = static_cast<int>(i + 1);
      const Value& v = row[i];
      switch (v.kind) {
        case sql::ValueKind::kInt:
          s.Bind(p, v.i);
          break;
        case sql::ValueKind::kDouble:
          s.Bind(p, v.d);
          break;
        case sql::ValueKind::kText:
          s.Bind(p, v.s);
          break;
        case sql::ValueKind::kBlob:
          s.BindBlob(p, v.s);
          break;
        case sql::ValueKind::kNull:
          s.BindNull(p);
          break;
      }
    }
    HDMAP_RETURN_IF_ERROR(s.Run().WithContext("copying " + t.name));
  }
  return Status::Ok();
}

// Copies a file durably in pieces (drive logs can be gigabytes): write to `to`.tmp, fsync, rename.
Status CopyFile(FileSystem& src_fs, const std::string& from, FileSystem& dst_fs, const std::string& to, bool fsync) {
  HDMAP_ASSIGN_OR_RETURN(uint64_t size, src_fs.FileSize(from));
  const std::string tmp = to + ".copy-tmp";
  HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<WritableFile> out, dst_fs.OpenWritable(tmp, OpenMode::kTruncate));
  constexpr uint64_t kPiece = 8ull << 20;
  Status s;
  for (uint64_t off = 0; off < size && s.ok(); off += kPiece) {
    auto piece = src_fs.ReadRange(from, off, std::min(kPiece, size - off));
    s = piece.ok() ? out->Append(*piece) : piece.status();
  }
  if (s.ok() && fsync) s = out->Sync();
  Status closed = out->Close();
  if (s.ok()) s = closed;
  if (s.ok()) s = dst_fs.Rename(tmp, to);
  if (!s.ok()) (void)dst_fs.Remove(tmp);
  return s.WithContext("copying " + from);
}

}  // namespace

Result<CopyStats> CopyStore(const EmbeddedStoreConfig& from, const EmbeddedStoreConfig& to) {
  HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<Engine> src, Engine::Open(from));
  HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<Engine> dst, Engine::Open(to));
  int64_t existing = 0;
  HDMAP_RETURN_IF_ERROR(dst->db().Read([&](sql::Connection& c) -> Status {
    HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT (SELECT COUNT(*) FROM maps) + (SELECT COUNT(*) FROM "
                                                  "uploads) + (SELECT COUNT(*) FROM jobs)"));
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    existing = row ? s.Int(0) : 0;
    return Status::Ok();
  }));
  if (existing != 0) {
    return Status::FailedPrecondition("the destination store is not empty (" + std::to_string(existing) +
                                      " maps, uploads and jobs): copy into a new one");
  }

  // One snapshot of every table of the source.
  std::vector<Table> tables(sizeof(kTables) / sizeof(kTables[0]));
  HDMAP_RETURN_IF_ERROR(src->db().Read([&](sql::Connection& c) -> Status {
    for (size_t i = 0; i < tables.size(); ++i) {
      tables[i] = Table{};
      HDMAP_RETURN_IF_ERROR(ReadTable(c, kTables[i], &tables[i]));
    }
    return Status::Ok();
  }));
  auto column = [](const Table& t, const std::string& name) -> int {
    for (size_t i = 0; i < t.columns.size(); ++i) {
      if (t.columns[i] == name) return static_cast<int>(i);
    }
    return -1;
  };
  CopyStats stats;
  // Bytes before the rows that name them: blobs (verified on the way), committed logs, open
  // uploads' parts.
  {
    const Table& blobs = tables[1];
    const int sha = column(blobs, "sha256"), bytes = column(blobs, "bytes"), hash = column(blobs, "content_hash");
    std::vector<BlobRef> refs;
    for (const auto& row : blobs.rows) {
      if (sha < 0 || bytes < 0 || hash < 0) return Status::Internal("blobs table without its columns");
      HDMAP_ASSIGN_OR_RETURN(std::string data,
                             src->ReadBlob(row[sha].s, static_cast<uint64_t>(row[bytes].i), row[hash].s));
      HDMAP_ASSIGN_OR_RETURN(BlobRef ref, dst->WriteBlob(data, row[hash].s));
      if (ref.sha256 != row[sha].s) return Status::DataLoss("blob " + row[sha].s + " hashes to " + ref.sha256);
      refs.push_back(ref);
      ++stats.blobs;
      stats.blob_bytes += data.size();
    }
    HDMAP_RETURN_IF_ERROR(dst->SyncBlobDirs(refs));
  }
  const bool same_root = from.root == to.root;
  {
    const Table& logs = tables[5];
    const int id = column(logs, "log_id");
    for (const auto& row : logs.rows) {
      if (id < 0) return Status::Internal("logs table without log_id");
      if (!same_root) {
        HDMAP_RETURN_IF_ERROR(
            CopyFile(src->fs(), src->LogFilePath(row[id].s), dst->fs(), dst->LogFilePath(row[id].s), to.fsync));
      }
      ++stats.logs;
    }
    const Table& uploads = tables[4];
    const int up = column(uploads, "upload_id"), state = column(uploads, "state");
    for (const auto& row : uploads.rows) {
      if (up < 0 || state < 0) return Status::Internal("uploads table without its columns");
      ++stats.uploads;
      if (row[state].i != static_cast<int64_t>(UploadState::kOpen) || same_root) continue;
      if (!src->fs().FileSize(src->PartPath(row[up].s)).ok()) continue;  // nothing received yet
      HDMAP_RETURN_IF_ERROR(
          CopyFile(src->fs(), src->PartPath(row[up].s), dst->fs(), dst->PartPath(row[up].s), to.fsync));
    }
    if (to.fsync && !same_root) {
      HDMAP_RETURN_IF_ERROR(dst->fs().SyncDir(dst->logs_dir()));
      HDMAP_RETURN_IF_ERROR(dst->fs().SyncDir(dst->uploads_dir()));
    }
  }
  // Every row in one transaction: the destination is empty or complete.
  HDMAP_RETURN_IF_ERROR(dst->db().Write([&](sql::Connection& c) -> Status {
    for (const Table& t : tables) HDMAP_RETURN_IF_ERROR(WriteTable(c, t));
    return Status::Ok();
  }));
  stats.maps = tables[0].rows.size();
  stats.tile_versions = tables[3].rows.size();
  stats.jobs = tables[6].rows.size();
  stats.reports = tables[7].rows.size();
  stats.regions = tables[8].rows.size();
  return stats;
}

}  // namespace hdmap::storage
