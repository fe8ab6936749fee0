// gtest helpers for the embedded-store tests (the fixtures themselves: store_fixtures.hpp).
#pragma once

#include <gtest/gtest.h>

#include <sqlite3.h>

#include <memory>
#include <ostream>
#include <string>

#include "store_fixtures.hpp"
#include "testing/pg_database.hpp"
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

/// Where a store test keeps its metadata: every store test runs on both.
enum class Backend { kSqlite, kPostgres };
inline const auto kBackends = ::testing::Values(Backend::kSqlite, Backend::kPostgres);
inline std::string BackendName(const ::testing::TestParamInfo<Backend>& info) {
  return info.param == Backend::kSqlite ? "Sqlite" : "Postgres";
}
inline void PrintTo(Backend b, std::ostream* os) { *os << (b == Backend::kSqlite ? "Sqlite" : "Postgres"); }

/// Base of the parameterised store tests: StoreConfig is ConfigFor plus, on kPostgres, this
/// test's own fresh database (created on first use, dropped with the test).
class BackendTest : public ::testing::TestWithParam<Backend> {
 protected:
  EmbeddedStoreConfig StoreConfig(const std::string& root, std::shared_ptr<FileSystem> fs = nullptr,
                                  std::function<int64_t()> clock = nullptr) {
    EmbeddedStoreConfig c = ConfigFor(root, std::move(fs), std::move(clock));
    if (GetParam() == Backend::kPostgres) {
      if (!pg_) pg_ = std::make_unique<hdmap::testing::PgDatabase>();
      c.database_url = pg_->url();
    }
    return c;
  }

 private:
  std::unique_ptr<hdmap::testing::PgDatabase> pg_;
};

}  // namespace hdmap::storage::testing
