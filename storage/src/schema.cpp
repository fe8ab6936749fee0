// Schema history of the embedded store. Never edit a migration that has shipped: add a new one.
//   v1  maps, content-addressed blobs, tile versions, applied jobs, uploads, committed logs, jobs
//   v2  change reports (reports, regions, report_regions) and job progress columns
//   v3  typed job kinds: jobs.kind and jobs.target_id (review-apply and revert jobs were
//       "review:<region>" / "revert:<job>" log ids with vehicle "review" / "revert")
//   v4  upload checkpoints: uploads.checkpoint and uploads.checkpoint_offset (they were files in
//       the server's <storage.root>/server-checkpoints folder)
//   v5  region revisions: regions.revision, the map version of the commit that last wrote the
//       region (0 for regions written before), for CommitJob's RegionGuard
// PostgreSQL (its own numbering, same tables and columns as SQLite's latest):
//   v1  the SQLite v4 schema; jobs.rowid is a BIGSERIAL (SQLite's implicit rowid orders jobs
//       created in the same nanosecond)
//   v2  regions.revision (as SQLite v5)
#include "schema.hpp"

#include <string>

#include "hdmap/storage/stores.hpp"

namespace hdmap::storage {
namespace {

constexpr const char* kV1 = R"sql(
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

// The columns of a change region, shared by the latest state (regions) and the per-report
// snapshots (report_regions).
#define HDMAP_REGION_COLUMNS                                           \
  "  region_id TEXT NOT NULL,\n"                                       \
  "  type INTEGER NOT NULL CHECK(type BETWEEN 0 AND 2),\n"             \
  "  min_x REAL NOT NULL, min_y REAL NOT NULL, min_z REAL NOT NULL,\n" \
  "  max_x REAL NOT NULL, max_y REAL NOT NULL, max_z REAL NOT NULL,\n" \
  "  volume_m3 REAL NOT NULL,\n"                                       \
  "  confidence REAL NOT NULL,\n"                                      \
  "  centroid_lat_deg REAL NOT NULL,\n"                                \
  "  centroid_lon_deg REAL NOT NULL,\n"                                \
  "  tiles TEXT NOT NULL,\n"                                           \
  "  supporting_frames INTEGER NOT NULL,\n"                            \
  "  supporting_logs INTEGER NOT NULL,\n"                              \
  "  state INTEGER NOT NULL CHECK(state IN (0, 1)),\n"                 \
  "  review INTEGER NOT NULL CHECK(review IN (0, 1, 2)),\n"            \
  "  review_comment TEXT NOT NULL,\n"                                  \
  "  reviewer TEXT NOT NULL,\n"                                        \
  "  job_ids TEXT NOT NULL,\n"                                         \
  "  first_seen_ns INTEGER NOT NULL,\n"                                \
  "  last_seen_ns INTEGER NOT NULL,\n"

constexpr const char* kV2 =
    "ALTER TABLE jobs ADD COLUMN stage TEXT NOT NULL DEFAULT '';\n"
    "ALTER TABLE jobs ADD COLUMN frames_done INTEGER NOT NULL DEFAULT 0;\n"
    "ALTER TABLE jobs ADD COLUMN frames_total INTEGER NOT NULL DEFAULT 0;\n"
    "ALTER TABLE jobs ADD COLUMN eta_s REAL NOT NULL DEFAULT 0;\n"
    "CREATE TABLE reports(\n"
    "  report_id TEXT PRIMARY KEY,\n"
    "  map_id TEXT NOT NULL,\n"
    "  job_id TEXT NOT NULL,\n"
    "  map_version INTEGER NOT NULL,\n"
    "  created_ns INTEGER NOT NULL,\n"
    "  summary_json TEXT NOT NULL,\n"
    "  UNIQUE(map_id, job_id),\n"
    "  FOREIGN KEY(map_id, job_id) REFERENCES applied_jobs(map_id, job_id)\n"
    ") STRICT;\n"
    "CREATE INDEX reports_by_map ON reports(map_id, created_ns);\n"
    "CREATE TABLE regions(\n"
    "  map_id TEXT NOT NULL REFERENCES maps(map_id),\n" HDMAP_REGION_COLUMNS
    "  held_evidence BLOB NOT NULL,\n"
    "  report_id TEXT NOT NULL REFERENCES reports(report_id),\n"
    "  reviewed_ns INTEGER NOT NULL DEFAULT 0,\n"
    "  updated_ns INTEGER NOT NULL,\n"
    "  PRIMARY KEY(map_id, region_id)\n"
    ") STRICT;\n"
    "CREATE INDEX regions_by_time ON regions(map_id, last_seen_ns);\n"
    "CREATE TABLE report_regions(\n"
    "  report_id TEXT NOT NULL REFERENCES reports(report_id),\n"
    "  ord INTEGER NOT NULL,\n" HDMAP_REGION_COLUMNS
    "  PRIMARY KEY(report_id, ord)\n"
    ") STRICT;\n";

#undef HDMAP_REGION_COLUMNS

constexpr const char* kV3 =
    "ALTER TABLE jobs ADD COLUMN kind INTEGER NOT NULL DEFAULT 0 CHECK(kind IN (0, 1, 2));\n"
    "ALTER TABLE jobs ADD COLUMN target_id TEXT NOT NULL DEFAULT '';\n"
    "DROP INDEX jobs_by_map_log;\n"
    "UPDATE jobs SET kind = 1, target_id = substr(log_id, 8), log_id = '', vehicle_id = ''\n"
    "  WHERE substr(log_id, 1, 7) = 'review:' AND vehicle_id = 'review';\n"
    "UPDATE jobs SET kind = 2, target_id = substr(log_id, 8), log_id = '', vehicle_id = ''\n"
    "  WHERE substr(log_id, 1, 7) = 'revert:' AND vehicle_id = 'revert';\n"
    "CREATE UNIQUE INDEX jobs_by_map_kind_log ON jobs(map_id, kind, log_id, target_id);\n";

constexpr const char* kV4 =
    "ALTER TABLE uploads ADD COLUMN checkpoint BLOB NOT NULL DEFAULT x'';\n"
    "ALTER TABLE uploads ADD COLUMN checkpoint_offset INTEGER NOT NULL DEFAULT 0\n"
    "  CHECK(checkpoint_offset >= 0 AND checkpoint_offset <= durable_offset);\n";

constexpr const char* kV5 =
    "ALTER TABLE regions ADD COLUMN revision INTEGER NOT NULL DEFAULT 0 CHECK(revision >= 0);\n"
    "CREATE INDEX regions_by_revision ON regions(map_id, revision);\n";

struct Migration {
  int version;
  const char* sql;
};

constexpr Migration kMigrations[] = {{1, kV1}, {2, kV2}, {3, kV3}, {4, kV4}, {5, kV5}};
static_assert(sizeof(kMigrations) / sizeof(kMigrations[0]) == kEmbeddedSchemaVersion,
              "one migration per schema version");

// Version of an open database inside a transaction: 0 for an empty database.
Result<int> CurrentVersion(sql::Connection& c) {
  int64_t app_id = 0, tables = 0, has_version = 0;
  {
    HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("PRAGMA application_id"));
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (row) app_id = s.Int(0);
  }
  {
    HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT COUNT(*), COALESCE(SUM(name = 'schema_version'), 0) "
                                                  "FROM sqlite_schema WHERE type = 'table' "
                                                  "AND name NOT LIKE 'sqlite_%'"));
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (row) {
      tables = s.Int(0);
      has_version = s.Int(1);
    }
  }
  if (app_id != 0 && app_id != kApplicationId) {
    return Status::FailedPrecondition("not an hdmap database (application_id " + std::to_string(app_id) + ")");
  }
  if (has_version == 0) {
    if (tables != 0) {
      return Status::FailedPrecondition("not an hdmap database: " + std::to_string(tables) +
                                        " tables but no schema_version table");
    }
    return 0;
  }
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT COALESCE(MAX(version), 0) FROM schema_version"));
  HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
  return row ? static_cast<int>(s.Int(0)) : 0;
}

// ------------------------------------------------------------------------------- PostgreSQL

// Types: TEXT, BIGINT for every integer (ids and counts are int64 in the stores), DOUBLE
// PRECISION for REAL, BYTEA for BLOB. Booleans stay integers 0/1 so the stores' SQL is one text.
#define HDMAP_PG_REGION_COLUMNS                                                                            \
  "  region_id TEXT NOT NULL,\n"                                                                           \
  "  type BIGINT NOT NULL CHECK(type BETWEEN 0 AND 2),\n"                                                  \
  "  min_x DOUBLE PRECISION NOT NULL, min_y DOUBLE PRECISION NOT NULL, min_z DOUBLE PRECISION NOT NULL,\n" \
  "  max_x DOUBLE PRECISION NOT NULL, max_y DOUBLE PRECISION NOT NULL, max_z DOUBLE PRECISION NOT NULL,\n" \
  "  volume_m3 DOUBLE PRECISION NOT NULL,\n"                                                               \
  "  confidence DOUBLE PRECISION NOT NULL,\n"                                                              \
  "  centroid_lat_deg DOUBLE PRECISION NOT NULL,\n"                                                        \
  "  centroid_lon_deg DOUBLE PRECISION NOT NULL,\n"                                                        \
  "  tiles TEXT NOT NULL,\n"                                                                               \
  "  supporting_frames BIGINT NOT NULL,\n"                                                                 \
  "  supporting_logs BIGINT NOT NULL,\n"                                                                   \
  "  state BIGINT NOT NULL CHECK(state IN (0, 1)),\n"                                                      \
  "  review BIGINT NOT NULL CHECK(review IN (0, 1, 2)),\n"                                                 \
  "  review_comment TEXT NOT NULL,\n"                                                                      \
  "  reviewer TEXT NOT NULL,\n"                                                                            \
  "  job_ids TEXT NOT NULL,\n"                                                                             \
  "  first_seen_ns BIGINT NOT NULL,\n"                                                                     \
  "  last_seen_ns BIGINT NOT NULL,\n"

constexpr const char* kPgV1 =
    "CREATE TABLE schema_version(version BIGINT PRIMARY KEY, applied_ns BIGINT NOT NULL);\n"
    "CREATE TABLE maps(\n"
    "  map_id TEXT PRIMARY KEY,\n"
    "  projector_yaml TEXT NOT NULL,\n"
    "  tile_size DOUBLE PRECISION NOT NULL,\n"
    "  ndt_resolutions TEXT NOT NULL,\n"
    "  evidence_resolution DOUBLE PRECISION NOT NULL,\n"
    "  review_policy BIGINT NOT NULL CHECK(review_policy IN (0, 1)),\n"
    "  confirmations_k BIGINT NOT NULL CHECK(confirmations_k >= 1),\n"
    "  created_ns BIGINT NOT NULL,\n"
    "  map_version BIGINT NOT NULL DEFAULT 0 CHECK(map_version >= 0));\n"
    "CREATE TABLE blobs(sha256 TEXT PRIMARY KEY, bytes BIGINT NOT NULL, content_hash TEXT NOT NULL,\n"
    "  created_ns BIGINT NOT NULL);\n"
    "CREATE TABLE applied_jobs(\n"
    "  map_id TEXT NOT NULL REFERENCES maps(map_id),\n"
    "  job_id TEXT NOT NULL,\n"
    "  map_version BIGINT NOT NULL,\n"
    "  tiles BIGINT NOT NULL,\n"
    "  applied_ns BIGINT NOT NULL,\n"
    "  PRIMARY KEY(map_id, job_id),\n"
    "  UNIQUE(map_id, map_version));\n"
    "CREATE TABLE tile_versions(\n"
    "  map_id TEXT NOT NULL,\n"
    "  ix BIGINT NOT NULL,\n"
    "  iy BIGINT NOT NULL,\n"
    "  version BIGINT NOT NULL CHECK(version >= 1),\n"
    "  map_version BIGINT NOT NULL CHECK(map_version >= 1),\n"
    "  job_id TEXT NOT NULL,\n"
    "  deleted BIGINT NOT NULL CHECK(deleted IN (0, 1)),\n"
    "  exact_sha256 TEXT REFERENCES blobs(sha256),\n"
    "  compact_sha256 TEXT REFERENCES blobs(sha256),\n"
    "  created_ns BIGINT NOT NULL,\n"
    "  PRIMARY KEY(map_id, ix, iy, version),\n"
    "  FOREIGN KEY(map_id, job_id) REFERENCES applied_jobs(map_id, job_id),\n"
    "  CHECK((deleted = 1) = (exact_sha256 IS NULL)),\n"
    "  CHECK((exact_sha256 IS NULL) = (compact_sha256 IS NULL)));\n"
    "CREATE INDEX tile_versions_by_map_version ON tile_versions(map_id, map_version);\n"
    "CREATE TABLE uploads(\n"
    "  upload_id TEXT PRIMARY KEY,\n"
    "  log_id TEXT NOT NULL,\n"
    "  vehicle_id TEXT NOT NULL,\n"
    "  map_id TEXT NOT NULL REFERENCES maps(map_id),\n"
    "  size_bytes BIGINT NOT NULL CHECK(size_bytes > 0),\n"
    "  sha256 TEXT NOT NULL,\n"
    "  state BIGINT NOT NULL CHECK(state IN (0, 1, 2)),\n"
    "  durable_offset BIGINT NOT NULL CHECK(durable_offset >= 0 AND durable_offset <= size_bytes),\n"
    "  job_id TEXT NOT NULL DEFAULT '',\n"
    "  created_ns BIGINT NOT NULL,\n"
    "  updated_ns BIGINT NOT NULL,\n"
    "  checkpoint BYTEA NOT NULL DEFAULT '',\n"
    "  checkpoint_offset BIGINT NOT NULL DEFAULT 0\n"
    "    CHECK(checkpoint_offset >= 0 AND checkpoint_offset <= durable_offset));\n"
    "CREATE UNIQUE INDEX uploads_open_by_log ON uploads(log_id) WHERE state = 0;\n"
    "CREATE INDEX uploads_by_state ON uploads(state, updated_ns);\n"
    "CREATE TABLE logs(\n"
    "  log_id TEXT PRIMARY KEY,\n"
    "  sha256 TEXT NOT NULL,\n"
    "  size_bytes BIGINT NOT NULL,\n"
    "  upload_id TEXT NOT NULL REFERENCES uploads(upload_id),\n"
    "  vehicle_id TEXT NOT NULL,\n"
    "  map_id TEXT NOT NULL,\n"
    "  committed_ns BIGINT NOT NULL);\n"
    "CREATE TABLE jobs(\n"
    "  rowid BIGSERIAL NOT NULL UNIQUE,\n"
    "  job_id TEXT PRIMARY KEY,\n"
    "  map_id TEXT NOT NULL REFERENCES maps(map_id),\n"
    "  log_id TEXT NOT NULL,\n"
    "  vehicle_id TEXT NOT NULL,\n"
    "  state BIGINT NOT NULL CHECK(state BETWEEN 0 AND 4),\n"
    "  attempts BIGINT NOT NULL DEFAULT 0,\n"
    "  lease_owner TEXT NOT NULL DEFAULT '',\n"
    "  lease_expiry_ns BIGINT NOT NULL DEFAULT 0,\n"
    "  result BYTEA NOT NULL DEFAULT '',\n"
    "  error TEXT NOT NULL DEFAULT '',\n"
    "  cancel_requested BIGINT NOT NULL DEFAULT 0,\n"
    "  created_ns BIGINT NOT NULL,\n"
    "  updated_ns BIGINT NOT NULL,\n"
    "  stage TEXT NOT NULL DEFAULT '',\n"
    "  frames_done BIGINT NOT NULL DEFAULT 0,\n"
    "  frames_total BIGINT NOT NULL DEFAULT 0,\n"
    "  eta_s DOUBLE PRECISION NOT NULL DEFAULT 0,\n"
    "  kind BIGINT NOT NULL DEFAULT 0 CHECK(kind IN (0, 1, 2)),\n"
    "  target_id TEXT NOT NULL DEFAULT '');\n"
    "CREATE INDEX jobs_by_state ON jobs(state, created_ns);\n"
    "CREATE UNIQUE INDEX jobs_by_map_kind_log ON jobs(map_id, kind, log_id, target_id);\n"
    "CREATE TABLE reports(\n"
    "  report_id TEXT PRIMARY KEY,\n"
    "  map_id TEXT NOT NULL,\n"
    "  job_id TEXT NOT NULL,\n"
    "  map_version BIGINT NOT NULL,\n"
    "  created_ns BIGINT NOT NULL,\n"
    "  summary_json TEXT NOT NULL,\n"
    "  UNIQUE(map_id, job_id),\n"
    "  FOREIGN KEY(map_id, job_id) REFERENCES applied_jobs(map_id, job_id));\n"
    "CREATE INDEX reports_by_map ON reports(map_id, created_ns);\n"
    "CREATE TABLE regions(\n"
    "  map_id TEXT NOT NULL REFERENCES maps(map_id),\n" HDMAP_PG_REGION_COLUMNS
    "  held_evidence BYTEA NOT NULL,\n"
    "  report_id TEXT NOT NULL REFERENCES reports(report_id),\n"
    "  reviewed_ns BIGINT NOT NULL DEFAULT 0,\n"
    "  updated_ns BIGINT NOT NULL,\n"
    "  PRIMARY KEY(map_id, region_id));\n"
    "CREATE INDEX regions_by_time ON regions(map_id, last_seen_ns);\n"
    "CREATE TABLE report_regions(\n"
    "  report_id TEXT NOT NULL REFERENCES reports(report_id),\n"
    "  ord BIGINT NOT NULL,\n" HDMAP_PG_REGION_COLUMNS "  PRIMARY KEY(report_id, ord));\n";

#undef HDMAP_PG_REGION_COLUMNS

constexpr const char* kPgV2 =
    "ALTER TABLE regions ADD COLUMN revision BIGINT NOT NULL DEFAULT 0 CHECK(revision >= 0);\n"
    "CREATE INDEX regions_by_revision ON regions(map_id, revision);\n";

constexpr Migration kPgMigrations[] = {{1, kPgV1}, {2, kPgV2}};
static_assert(sizeof(kPgMigrations) / sizeof(kPgMigrations[0]) == kPostgresSchemaVersion,
              "one migration per schema version");

// The advisory lock key every hdmap process takes to migrate ("HDMP").
constexpr int64_t kPgMigrationLock = kApplicationId;

}  // namespace

Status MigrateSchema(sql::Connection& c, int64_t now_ns, int* from_version) {
  bool first = true;
  while (true) {
    HDMAP_RETURN_IF_ERROR(c.Exec("BEGIN IMMEDIATE"));
    auto step = [&]() -> Result<bool> {
      HDMAP_ASSIGN_OR_RETURN(int v, CurrentVersion(c));
      if (first && from_version != nullptr) *from_version = v;
      first = false;
      if (v > kEmbeddedSchemaVersion) {
        return Status::FailedPrecondition("database schema version " + std::to_string(v) +
                                          " is newer than this binary's (" + std::to_string(kEmbeddedSchemaVersion) +
                                          "): upgrade hdmap");
      }
      if (v == kEmbeddedSchemaVersion) return false;
      const Migration& m = kMigrations[v];
      HDMAP_RETURN_IF_ERROR(c.Exec(m.sql).WithContext("migration to schema v" + std::to_string(m.version)));
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("INSERT INTO schema_version(version, applied_ns) VALUES (?1, ?2)"));
      HDMAP_RETURN_IF_ERROR(s.Bind(1, m.version).Bind(2, now_ns).Run());
      static_assert(kApplicationId == 1212435792, "the PRAGMA below spells kApplicationId");
      HDMAP_RETURN_IF_ERROR(c.Exec("PRAGMA application_id = 1212435792"));
      return true;
    };
    Result<bool> applied = step();
    if (!applied.ok() || !*applied) {
      (void)c.Exec(applied.ok() ? "COMMIT" : "ROLLBACK");
      if (!applied.ok()) return applied.status();
      return Status::Ok();
    }
    HDMAP_RETURN_IF_ERROR(c.Exec("COMMIT"));
  }
}

Status MigratePostgresSchema(sql::Connection& c, int64_t now_ns, int* from_version) {
  HDMAP_RETURN_IF_ERROR(c.Exec("BEGIN"));
  auto run = [&]() -> Status {
    {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT pg_advisory_xact_lock(?1)"));
      HDMAP_RETURN_IF_ERROR(s.Bind(1, kPgMigrationLock).Run());
    }
    int64_t tables = 0, has_version = 0;
    {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT COUNT(*), COUNT(*) FILTER (WHERE table_name = "
                                                    "'schema_version') FROM information_schema.tables "
                                                    "WHERE table_schema = current_schema()"));
      HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
      if (row) {
        tables = s.Int(0);
        has_version = s.Int(1);
      }
    }
    int v = 0;
    if (has_version == 0 && tables != 0) {
      return Status::FailedPrecondition("not an hdmap database: " + std::to_string(tables) +
                                        " tables but no schema_version table");
    }
    if (has_version != 0) {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT COALESCE(MAX(version), 0) FROM schema_version"));
      HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
      v = row ? static_cast<int>(s.Int(0)) : 0;
    }
    if (from_version != nullptr) *from_version = v;
    if (v > kPostgresSchemaVersion) {
      return Status::FailedPrecondition("database schema version " + std::to_string(v) +
                                        " is newer than this binary's (" + std::to_string(kPostgresSchemaVersion) +
                                        "): upgrade hdmap");
    }
    for (; v < kPostgresSchemaVersion; ++v) {
      const Migration& m = kPgMigrations[v];
      HDMAP_RETURN_IF_ERROR(c.Exec(m.sql).WithContext("migration to schema v" + std::to_string(m.version)));
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("INSERT INTO schema_version(version, applied_ns) VALUES (?1, ?2)"));
      HDMAP_RETURN_IF_ERROR(s.Bind(1, m.version).Bind(2, now_ns).Run());
    }
    return Status::Ok();
  };
  Status s = run();
  (void)c.Exec(s.ok() ? "COMMIT" : "ROLLBACK");
  return s;
}

}  // namespace hdmap::storage
