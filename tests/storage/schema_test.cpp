// Schema versioning of the embedded store: migration from an older database, refusal of a
// newer or foreign one, corruption reported as DATA_LOSS.
#include <gtest/gtest.h>
#include <sqlite3.h>

#include <filesystem>
#include <fstream>

#include "store_test_util.hpp"

namespace hdmap::storage {
namespace {

using testing::MakeWrite;
using testing::Sha256Of;
using testing::TestMap;
namespace fs = std::filesystem;

// Schema v1 exactly as it shipped (a frozen copy: the test must not follow later edits of the
// library's migration code, or it would no longer test an old database).
constexpr const char* kFrozenV1 = R"sql(
CREATE TABLE schema_version(
  version INTEGER PRIMARY KEY,
  applied_ns INTEGER NOT NULL
) STRICT;

CREATE TABLE maps(
  map_id TEXT PRIMARY KEY,
  projector_yaml TEXT NOT NULL,
  tile_size REAL NOT NULL,
  ndt_resolutions TEXT NOT NULL,
  evidence_resolution REAL NOT NULL,
  review_policy INTEGER NOT NULL CHECK(review_policy IN (0, 1)),
  confirmations_k INTEGER NOT NULL CHECK(confirmations_k >= 1),
  created_ns INTEGER NOT NULL,
  map_version INTEGER NOT NULL DEFAULT 0 CHECK(map_version >= 0)
) STRICT;

CREATE TABLE blobs(
  sha256 TEXT PRIMARY KEY,
  bytes INTEGER NOT NULL,
  content_hash TEXT NOT NULL,
  created_ns INTEGER NOT NULL
) STRICT;

CREATE TABLE applied_jobs(
  map_id TEXT NOT NULL REFERENCES maps(map_id),
  job_id TEXT NOT NULL,
  map_version INTEGER NOT NULL,
  tiles INTEGER NOT NULL,
  applied_ns INTEGER NOT NULL,
  PRIMARY KEY(map_id, job_id),
  UNIQUE(map_id, map_version)
) STRICT;

CREATE TABLE tile_versions(
  map_id TEXT NOT NULL,
  ix INTEGER NOT NULL,
  iy INTEGER NOT NULL,
  version INTEGER NOT NULL CHECK(version >= 1),
  map_version INTEGER NOT NULL CHECK(map_version >= 1),
  job_id TEXT NOT NULL,
  deleted INTEGER NOT NULL CHECK(deleted IN (0, 1)),
  exact_sha256 TEXT REFERENCES blobs(sha256),
  compact_sha256 TEXT REFERENCES blobs(sha256),
  created_ns INTEGER NOT NULL,
  PRIMARY KEY(map_id, ix, iy, version),
  FOREIGN KEY(map_id, job_id) REFERENCES applied_jobs(map_id, job_id),
  CHECK((deleted = 1) = (exact_sha256 IS NULL)),
  CHECK((exact_sha256 IS NULL) = (compact_sha256 IS NULL))
) STRICT, WITHOUT ROWID;
CREATE INDEX tile_versions_by_map_version ON tile_versions(map_id, map_version);

CREATE TABLE uploads(
  upload_id TEXT PRIMARY KEY,
  log_id TEXT NOT NULL,
  vehicle_id TEXT NOT NULL,
  map_id TEXT NOT NULL REFERENCES maps(map_id),
  size_bytes INTEGER NOT NULL CHECK(size_bytes > 0),
  sha256 TEXT NOT NULL,
  state INTEGER NOT NULL CHECK(state IN (0, 1, 2)),
  durable_offset INTEGER NOT NULL CHECK(durable_offset >= 0 AND durable_offset <= size_bytes),
  job_id TEXT NOT NULL DEFAULT '',
  created_ns INTEGER NOT NULL,
  updated_ns INTEGER NOT NULL
) STRICT;
CREATE UNIQUE INDEX uploads_open_by_log ON uploads(log_id) WHERE state = 0;
CREATE INDEX uploads_by_state ON uploads(state, updated_ns);

CREATE TABLE logs(
  log_id TEXT PRIMARY KEY,
  sha256 TEXT NOT NULL,
  size_bytes INTEGER NOT NULL,
  upload_id TEXT NOT NULL REFERENCES uploads(upload_id),
  vehicle_id TEXT NOT NULL,
  map_id TEXT NOT NULL,
  committed_ns INTEGER NOT NULL
) STRICT;

CREATE TABLE jobs(
  job_id TEXT PRIMARY KEY,
  map_id TEXT NOT NULL REFERENCES maps(map_id),
  log_id TEXT NOT NULL,
  vehicle_id TEXT NOT NULL,
  state INTEGER NOT NULL CHECK(state BETWEEN 0 AND 4),
  attempts INTEGER NOT NULL DEFAULT 0,
  lease_owner TEXT NOT NULL DEFAULT '',
  lease_expiry_ns INTEGER NOT NULL DEFAULT 0,
  result BLOB NOT NULL DEFAULT x'',
  error TEXT NOT NULL DEFAULT '',
  cancel_requested INTEGER NOT NULL DEFAULT 0,
  created_ns INTEGER NOT NULL,
  updated_ns INTEGER NOT NULL
) STRICT;
CREATE UNIQUE INDEX jobs_by_map_log ON jobs(map_id, log_id);
CREATE INDEX jobs_by_state ON jobs(state, created_ns);
)sql";

// Raw SQLite access, independent of the library.
class RawDb {
 public:
  explicit RawDb(const std::string& path) { EXPECT_EQ(sqlite3_open(path.c_str(), &db_), SQLITE_OK); }
  ~RawDb() { sqlite3_close(db_); }
  void Exec(const std::string& sql) {
    char* err = nullptr;
    EXPECT_EQ(sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "") << "\n" << sql;
    sqlite3_free(err);
  }
  int64_t Int(const std::string& sql) {
    sqlite3_stmt* s = nullptr;
    EXPECT_EQ(sqlite3_prepare_v2(db_, sql.c_str(), -1, &s, nullptr), SQLITE_OK) << sql;
    int64_t v = -1;
    if (s != nullptr && sqlite3_step(s) == SQLITE_ROW) v = sqlite3_column_int64(s, 0);
    sqlite3_finalize(s);
    return v;
  }

 private:
  sqlite3* db_ = nullptr;
};

std::string Db(const ::hdmap::testing::TempDir& d) { return (fs::path(d.path()) / "hdmap.db").string(); }

TEST(SchemaTest, AVersion1DatabaseIsMigratedWithItsData) {
  ::hdmap::testing::TempDir dir;
  const TileWrite w = MakeWrite("m1", {3, 4}, 1);
  {
    RawDb db(Db(dir));
    db.Exec("PRAGMA journal_mode=WAL");
    db.Exec(kFrozenV1);
    db.Exec("INSERT INTO schema_version VALUES (1, 1700000000000000000)");
    db.Exec("PRAGMA application_id = 1212435792");
    db.Exec("INSERT INTO maps VALUES ('m1', 'projector_type: Local', 64.0, '2,1', 0.5, 0, 1, 1700000000000000000, 1)");
    db.Exec("INSERT INTO applied_jobs VALUES ('m1', 'import-1', 1, 1, 1700000000000000000)");
    const std::string e = Sha256Of(w.exact_blob), c = Sha256Of(w.compact_blob);
    db.Exec("INSERT INTO blobs VALUES ('" + e + "', " + std::to_string(w.exact_blob.size()) + ", '" +
            codec::ContentHash(w.exact_blob) + "', 1), ('" + c + "', " + std::to_string(w.compact_blob.size()) + ", '" +
            codec::ContentHash(w.compact_blob) + "', 1)");
    db.Exec("INSERT INTO tile_versions VALUES ('m1', 3, 4, 1, 1, 'import-1', 0, '" + e + "', '" + c +
            "', 1700000000000000000)");
    db.Exec(
        "INSERT INTO jobs(job_id, map_id, log_id, vehicle_id, state, created_ns, updated_ns) "
        "VALUES ('job-old', 'm1', 'log-old', 'veh-1', 0, 1, 1)");
    // Before v3, review-apply and revert jobs were spelled as log ids.
    db.Exec(
        "INSERT INTO jobs(job_id, map_id, log_id, vehicle_id, state, created_ns, updated_ns) "
        "VALUES ('job-rev', 'm1', 'review:reg-7', 'review', 3, 2, 2), "
        "('job-undo', 'm1', 'revert:job-old', 'revert', 3, 3, 3)");
    // An upload left open by a v1 server (its checkpoint then lived in a server folder).
    db.Exec("INSERT INTO uploads VALUES ('up-old', 'log-open', 'veh-1', 'm1', 1000, '" + std::string(64, 'a') +
            "', 0, 100, '', 1, 1)");
    // Blob files in the documented layout: blobs/<first 2 hex digits>/<remaining 62>.
    for (const std::string* b : {&w.exact_blob, &w.compact_blob}) {
      const std::string sha = Sha256Of(*b);
      fs::create_directories(fs::path(dir.path()) / "blobs" / sha.substr(0, 2));
      std::ofstream(fs::path(dir.path()) / "blobs" / sha.substr(0, 2) / sha.substr(2), std::ios::binary) << *b;
    }
  }
  auto s = OpenEmbeddedStore(testing::ConfigFor(dir.path()));
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  auto m = s->tiles->GetMap("m1");
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  EXPECT_EQ(m->map_version, 1u);
  EXPECT_EQ(m->tile_config.ndt_resolutions, (std::vector<double>{2.0, 1.0}));
  auto info = s->tiles->GetTileInfo("m1", {3, 4});
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_EQ(info->job_id, "import-1");
  EXPECT_EQ(*s->tiles->ReadTileBlob("m1", {3, 4}, 1, 1), w.exact_blob);
  EXPECT_EQ(*s->tiles->ReadTileBlob("m1", {3, 4}, 1, 2), w.compact_blob);

  // v3: the jobs' kinds and targets, from the old log-id spelling; idempotent under the new keys.
  auto rev = s->jobs->Get("job-rev");
  ASSERT_TRUE(rev.ok()) << rev.status().ToString();
  EXPECT_EQ(rev->kind, JobKind::kReviewApply);
  EXPECT_EQ(rev->target_id, "reg-7");
  EXPECT_EQ(rev->log_id, "");
  EXPECT_EQ(rev->vehicle_id, "");
  auto undo = s->jobs->Get("job-undo");
  ASSERT_TRUE(undo.ok()) << undo.status().ToString();
  EXPECT_EQ(undo->kind, JobKind::kRevert);
  EXPECT_EQ(undo->target_id, "job-old");
  EXPECT_EQ(s->jobs->Enqueue(JobSpec::ReviewApply("m1", "reg-7"))->job_id, "job-rev");
  EXPECT_EQ(s->jobs->Enqueue(JobSpec::Revert("m1", "job-old"))->job_id, "job-undo");
  JobFilter reverts;
  reverts.kind = JobKind::kRevert;
  ASSERT_EQ(s->jobs->List(reverts)->size(), 1u);

  // v4: upload checkpoints in the store; an open upload migrates with none, bounded by its
  // durable offset.
  auto ckpt = s->logs->LoadUploadCheckpoint("up-old");
  ASSERT_TRUE(ckpt.ok()) << ckpt.status().ToString();
  EXPECT_EQ(ckpt->offset, 0u);
  EXPECT_TRUE(ckpt->state.empty());
  HDMAP_EXPECT_CODE(s->logs->SaveUploadCheckpoint("up-old", {101, "state"}), kFailedPrecondition);
  HDMAP_ASSERT_OK(s->logs->SaveUploadCheckpoint("up-old", {100, "state"}));
  EXPECT_EQ(s->logs->LoadUploadCheckpoint("up-old")->state, "state");

  // The v2 additions work on the migrated data: job progress columns and change reports.
  auto job = s->jobs->Get("job-old");
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  EXPECT_EQ(job->kind, JobKind::kDriveLog);
  EXPECT_EQ(job->progress.stage, "");
  auto leased = s->jobs->Lease("w1", 10'000);
  ASSERT_TRUE(leased.ok() && leased->has_value());
  HDMAP_ASSERT_OK(s->jobs->Heartbeat("job-old", "w1", 10'000, {"register", 5, 10, 1.0}));
  EXPECT_EQ(s->jobs->Get("job-old")->progress.frames_done, 5u);
  JobCommit c{"m1", "job-old", {MakeWrite("m1", {3, 4}, 2)}, ChangeReport{}, std::nullopt};
  c.report->regions.resize(1);
  c.report->regions[0].region_id = "r-1";
  auto v = s->tiles->CommitJob(c);
  ASSERT_TRUE(v.ok()) << v.status().ToString();
  EXPECT_EQ(*v, 2u);
  EXPECT_EQ(s->tiles->GetTileInfo("m1", {3, 4})->version, 2u);
  // v5: the region carries the map version of the commit that wrote it.
  EXPECT_EQ(s->reports->GetRegion("m1", "r-1")->revision, 2u);
  s = Status::Internal("closed");  // release the store before inspecting the file

  RawDb db(Db(dir));
  EXPECT_EQ(db.Int("SELECT MAX(version) FROM schema_version"), kEmbeddedSchemaVersion);
  EXPECT_EQ(db.Int("SELECT COUNT(*) FROM schema_version"), kEmbeddedSchemaVersion);  // the history is kept
  EXPECT_EQ(db.Int("PRAGMA foreign_key_check"), -1);                                 // no rows: no dangling references
}

// A PostgreSQL database at schema v1 (before region revisions) is brought to v2 at open with its
// regions kept (revision 0); a commit then stamps the revision and the guard sees it.
TEST(SchemaTest, APostgresVersion1DatabaseIsMigratedWithItsRegions) {
  ::hdmap::testing::TempDir dir;
  ::hdmap::testing::PgDatabase db;
  EmbeddedStoreConfig c = testing::ConfigFor(dir.path());
  c.database_url = db.url();
  {
    auto s = OpenEmbeddedStore(c);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));
    JobCommit jc{"m1", "job-1", {}, ChangeReport{}, std::nullopt};
    jc.report->regions.resize(1);
    jc.report->regions[0].region_id = "r-1";
    ASSERT_TRUE(s->tiles->CommitJob(jc).ok());
  }
  // Back to v1, as the previous release left it.
  ::hdmap::testing::PgDatabase::Admin(db.url(),
                                      "DROP INDEX regions_by_revision; ALTER TABLE regions DROP COLUMN "
                                      "revision; DELETE FROM schema_version WHERE version = 2");
  EXPECT_EQ(::hdmap::testing::PgDatabase::QueryInt(db.url(), "SELECT MAX(version) FROM schema_version"), 1);
  auto s = OpenEmbeddedStore(c);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(::hdmap::testing::PgDatabase::QueryInt(db.url(), "SELECT MAX(version) FROM schema_version"), 2);
  auto r = s->reports->GetRegion("m1", "r-1");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->revision, 0u);
  JobCommit again{"m1", "job-2", {}, ChangeReport{}, RegionGuard{0, {0, 0, 0}, {1, 1, 0}}};
  again.report->regions.resize(1);
  again.report->regions[0].region_id = "r-1";
  auto v = s->tiles->CommitJob(again);
  ASSERT_TRUE(v.ok()) << v.status().ToString();  // revision 0 is not after the guard's read
  EXPECT_EQ(s->reports->GetRegion("m1", "r-1")->revision, *v);
}

TEST(SchemaTest, ReopeningACurrentDatabaseChangesNothing) {
  ::hdmap::testing::TempDir dir;
  {
    auto s = OpenEmbeddedStore(testing::ConfigFor(dir.path()));
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));
  }
  auto s = OpenEmbeddedStore(testing::ConfigFor(dir.path()));
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_TRUE(s->tiles->GetMap("m1").ok());
  RawDb db(Db(dir));
  EXPECT_EQ(db.Int("SELECT COUNT(*) FROM schema_version"), kEmbeddedSchemaVersion);
  EXPECT_EQ(db.Int("PRAGMA application_id"), 0x48444d50);
}

TEST(SchemaTest, ANewerDatabaseIsRefused) {
  ::hdmap::testing::TempDir dir;
  {
    auto s = OpenEmbeddedStore(testing::ConfigFor(dir.path()));
    ASSERT_TRUE(s.ok());
  }
  {
    RawDb db(Db(dir));
    db.Exec("INSERT INTO schema_version VALUES (" + std::to_string(kEmbeddedSchemaVersion + 1) + ", 1)");
  }
  auto s = OpenEmbeddedStore(testing::ConfigFor(dir.path()));
  EXPECT_EQ(s.status().code(), StatusCode::kFailedPrecondition) << s.status().ToString();
  EXPECT_NE(s.status().message().find("newer than this binary"), std::string::npos) << s.status().message();
  RawDb db(Db(dir));
  EXPECT_EQ(db.Int("SELECT MAX(version) FROM schema_version"), kEmbeddedSchemaVersion + 1);  // untouched
}

TEST(SchemaTest, AForeignDatabaseIsRefused) {
  ::hdmap::testing::TempDir dir;
  {
    RawDb db(Db(dir));
    db.Exec("CREATE TABLE customers(id INTEGER PRIMARY KEY)");
  }
  auto s = OpenEmbeddedStore(testing::ConfigFor(dir.path()));
  EXPECT_EQ(s.status().code(), StatusCode::kFailedPrecondition) << s.status().ToString();
  EXPECT_NE(s.status().message().find("not an hdmap database"), std::string::npos);
}

TEST(SchemaTest, ACorruptDatabaseIsDataLoss) {
  ::hdmap::testing::TempDir dir;
  std::ofstream(Db(dir), std::ios::binary) << testing::LogBytes(16 * 1024, 1);
  auto s = OpenEmbeddedStore(testing::ConfigFor(dir.path()));
  EXPECT_EQ(s.status().code(), StatusCode::kDataLoss) << s.status().ToString();
}

TEST(SchemaTest, BadConfigsAreRejected) {
  EmbeddedStoreConfig c;
  HDMAP_EXPECT_CODE(OpenEmbeddedStore(c).status(), kInvalidArgument);
  ::hdmap::testing::TempDir dir;
  c = testing::ConfigFor((fs::path(dir.path()) / "missing" / "root").string());
  HDMAP_EXPECT_CODE(OpenEmbeddedStore(c).status(), kUnavailable);
  c = testing::ConfigFor(dir.path());
  c.read_connections = -1;
  HDMAP_EXPECT_CODE(OpenEmbeddedStore(c).status(), kInvalidArgument);
  c = testing::ConfigFor(dir.path());
  c.max_job_attempts = 0;
  HDMAP_EXPECT_CODE(OpenEmbeddedStore(c).status(), kInvalidArgument);
  // One connection shared by readers and the writer works too (read_connections = 0).
  c = testing::ConfigFor(dir.path());
  c.read_connections = 0;
  auto s = OpenEmbeddedStore(c);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));
  EXPECT_EQ(s->tiles->ListMaps()->size(), 1u);
}

}  // namespace
}  // namespace hdmap::storage
