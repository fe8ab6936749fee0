// gtest helpers for the embedded-store tests (the fixtures themselves: store_fixtures.hpp).
#pragma once

#include <gtest/gtest.h>

#include <sqlite3.h>

#include <fstream>
#include <memory>
#include <optional>
#include <ostream>
#include <random>
#include <string>

#include "store_fixtures.hpp"
#include "testing/pg_database.hpp"
#include "testing/s3_server.hpp"
#include "testing/temp_dir.hpp"

#define HDMAP_ASSERT_OK(expr)                                           \
  do {                                                                  \
    const ::hdmap::Status hdmap_s_ = (expr);                            \
    ASSERT_TRUE(hdmap_s_.ok()) << #expr << ": " << hdmap_s_.ToString(); \
  } while (false)

#define HDMAP_EXPECT_CODE(expr, code_)                                                              \
  do {                                                                                              \
    const ::hdmap::Status hdmap_s_ = (expr);                                                        \
    EXPECT_EQ(hdmap_s_.code(), ::hdmap::StatusCode::code_) << #expr << ": " << hdmap_s_.ToString(); \
  } while (false)

namespace hdmap::storage::testing {

/// The integer in the first row and column of `sql` on the SQLite database at `path` (-1: error).
inline long long SqliteQueryInt(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  long long v = -1;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_stmt* st = nullptr;
    if (sqlite3_prepare_v2(db, sql.c_str(), -1, &st, nullptr) == SQLITE_OK && sqlite3_step(st) == SQLITE_ROW) {
      v = sqlite3_column_int64(st, 0);
    }
    sqlite3_finalize(st);
  }
  sqlite3_close(db);
  return v;
}

using hdmap::testing::S3ServerFile;

/// A fresh bucket (created at open) on the S3 test server, keys under "maps/"; `endpoint`
/// overrides the server's (a proxy in front of it).
inline S3Config TestBucket(const std::string& endpoint = "") {
  std::random_device rd;
  S3Config c;
  c.endpoint = endpoint.empty() ? S3ServerFile("endpoint") : endpoint;
  c.access_key = S3ServerFile("access_key");
  c.secret_key = S3ServerFile("secret_key");
  c.bucket = "hdmap-test-" + std::to_string(rd() % 1000000000u);
  c.prefix = "maps/";
  c.create_bucket = true;
  return c;
}

/// Where a store test keeps its metadata and tile blobs: every store test runs on SQLite and
/// PostgreSQL with blob files; the tile and report tests also on PostgreSQL with blobs in S3.
enum class Backend { kSqlite, kPostgres, kPostgresS3 };
inline const auto kBackends = ::testing::Values(Backend::kSqlite, Backend::kPostgres);
inline const auto kBlobBackends = ::testing::Values(Backend::kSqlite, Backend::kPostgres, Backend::kPostgresS3);
inline const char* BackendLabel(Backend b) {
  return b == Backend::kSqlite ? "Sqlite" : b == Backend::kPostgres ? "Postgres" : "PostgresS3";
}
inline std::string BackendName(const ::testing::TestParamInfo<Backend>& info) { return BackendLabel(info.param); }
inline void PrintTo(Backend b, std::ostream* os) { *os << BackendLabel(b); }

/// Base of the parameterised store tests: StoreConfig is ConfigFor plus, on PostgreSQL, this
/// test's own fresh database (created on first use, dropped with the test) and, on kPostgresS3,
/// its own bucket.
class BackendTest : public ::testing::TestWithParam<Backend> {
 protected:
  EmbeddedStoreConfig StoreConfig(const std::string& root, std::shared_ptr<FileSystem> fs = nullptr,
                                  std::function<int64_t()> clock = nullptr) {
    EmbeddedStoreConfig c = ConfigFor(root, std::move(fs), std::move(clock));
    if (GetParam() != Backend::kSqlite) {
      if (!pg_) pg_ = std::make_unique<hdmap::testing::PgDatabase>();
      c.database_url = pg_->url();
    }
    if (GetParam() == Backend::kPostgresS3) {
      if (!bucket_) bucket_ = TestBucket();
      c.blobs_s3 = *bucket_;
    }
    return c;
  }
  /// Tile blobs are files under the root (not S3).
  bool BlobFiles() const { return GetParam() != Backend::kPostgresS3; }

 private:
  std::unique_ptr<hdmap::testing::PgDatabase> pg_;
  std::optional<S3Config> bucket_;
};

}  // namespace hdmap::storage::testing
