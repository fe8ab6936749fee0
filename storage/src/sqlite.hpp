// The SQLite engine of the SQL layer (sql.hpp; internal to hdmap_storage).
//
//  - one writer connection behind a mutex: every write transaction is BEGIN IMMEDIATE, so the
//    write lock is taken up front and no transaction ever has to upgrade (nor run twice);
//  - a bounded pool of reader connections (WAL lets readers run beside the writer on a snapshot);
//  - a cache of prepared statements per connection (one per SQL text); connections are opened
//    SQLITE_OPEN_NOMUTEX and used by one thread at a time.
//
// Error mapping (SqliteStatus): SQLITE_FULL → RESOURCE_EXHAUSTED, SQLITE_CORRUPT/NOTADB → DATA_LOSS,
// SQLITE_BUSY/LOCKED → UNAVAILABLE, SQLITE_CANTOPEN → UNAVAILABLE, SQLITE_NOMEM → RESOURCE_EXHAUSTED,
// SQLITE_CONSTRAINT → FAILED_PRECONDITION, SQLITE_READONLY/PERM → PERMISSION_DENIED, else INTERNAL.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"
#include "sql.hpp"

struct sqlite3;

namespace hdmap::storage::sql {

Status SqliteStatus(int rc, sqlite3* db, std::string_view context);

struct SqliteOptions {
  std::string path;
  bool fsync = true;
  int64_t busy_timeout_ms = 5000;
  int read_connections = 4;  ///< 0: reads use the writer connection under its mutex
};

/// Opens the writer connection (WAL, synchronous FULL unless !fsync, foreign keys on); reader
/// connections open on demand, query-only. Errors: UNAVAILABLE (cannot open, not WAL), DATA_LOSS
/// (not a database).
Result<std::unique_ptr<Database>> OpenSqlite(const SqliteOptions& options);

}  // namespace hdmap::storage::sql
