// Thin RAII layer over the SQLite C API (internal to hdmap_storage).
//
//  - `Connection`: one sqlite3 handle with a cache of prepared statements (one per SQL text).
//    A connection is used by one thread at a time (opened SQLITE_OPEN_NOMUTEX).
//  - `Stmt`: a borrowed cached statement; binds by 1-based index, steps, reads columns, and is
//    reset with its bindings cleared when it goes out of scope.
//  - `Database`: one writer connection behind a mutex (every write transaction is BEGIN
//    IMMEDIATE, so the write lock is taken up front and no transaction ever has to upgrade) and a
//    bounded pool of reader connections (WAL lets readers run beside the writer on a snapshot).
//
// Error mapping (SqliteStatus): SQLITE_FULL → RESOURCE_EXHAUSTED, SQLITE_CORRUPT/NOTADB → DATA_LOSS,
// SQLITE_BUSY/LOCKED → UNAVAILABLE, SQLITE_CANTOPEN → UNAVAILABLE, SQLITE_NOMEM → RESOURCE_EXHAUSTED,
// SQLITE_CONSTRAINT → FAILED_PRECONDITION, SQLITE_READONLY/PERM → PERMISSION_DENIED, else INTERNAL.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "hdmap/core/status.hpp"

struct sqlite3;
struct sqlite3_stmt;

namespace hdmap::storage::sql {

Status SqliteStatus(int rc, sqlite3* db, std::string_view context);

class Stmt {
 public:
  Stmt(sqlite3* db, sqlite3_stmt* stmt, const char* sql) : db_(db), stmt_(stmt), sql_(sql) {}
  Stmt(Stmt&& o) noexcept : db_(o.db_), stmt_(o.stmt_), sql_(o.sql_), bind_status_(std::move(o.bind_status_)) {
    o.stmt_ = nullptr;
  }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  Stmt& operator=(Stmt&&) = delete;
  ~Stmt();

  Stmt& Bind(int index, int64_t value);
  Stmt& Bind(int index, uint64_t value);  ///< stored as int64; values ≥ 2^63 are a bind error
  Stmt& Bind(int index, int value) { return Bind(index, static_cast<int64_t>(value)); }
  Stmt& Bind(int index, uint32_t value) { return Bind(index, static_cast<int64_t>(value)); }
  Stmt& Bind(int index, bool value) { return Bind(index, static_cast<int64_t>(value ? 1 : 0)); }
  Stmt& Bind(int index, double value);
  Stmt& Bind(int index, std::string_view text);
  Stmt& Bind(int index, const char* text) { return Bind(index, std::string_view(text)); }
  Stmt& Bind(int index, const std::string& text) { return Bind(index, std::string_view(text)); }
  Stmt& BindBlob(int index, std::string_view bytes);
  Stmt& BindNull(int index);

  /// One step: true when a row is available, false when done.
  Result<bool> Step();
  /// Steps a statement that returns no rows (INSERT/UPDATE/DELETE).
  Status Run();

  int64_t Int(int col) const;
  uint64_t UInt(int col) const;  ///< negative values read as 0
  double Double(int col) const;
  std::string Text(int col) const;
  std::string Blob(int col) const;
  bool IsNull(int col) const;

 private:
  void NoteBind(int rc, int index);
  sqlite3* db_;
  sqlite3_stmt* stmt_;
  const char* sql_;
  Status bind_status_;
};

class Connection {
 public:
  struct Options {
    std::string path;
    bool fsync = true;
    int64_t busy_timeout_ms = 5000;
    bool query_only = false;
  };
  static Result<std::unique_ptr<Connection>> Open(const Options& options);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  /// Runs one or more statements without results.
  Status Exec(const char* sql);
  /// A cached prepared statement for this SQL text (one per text: a statement must not be
  /// borrowed twice at the same time).
  Result<Stmt> Prepare(const std::string& sql);
  /// Rows changed by the last INSERT/UPDATE/DELETE.
  int64_t Changes() const;
  sqlite3* raw() { return db_; }

 private:
  explicit Connection(sqlite3* db) : db_(db) {}
  sqlite3* db_;
  std::unordered_map<std::string, sqlite3_stmt*> cache_;
};

class Database {
 public:
  struct Options {
    Connection::Options connection;
    int read_connections = 4;  ///< 0: reads use the writer connection under its mutex
  };
  /// Opens the writer connection only; `EnableReaders` after the schema is migrated.
  static Result<std::unique_ptr<Database>> Open(const Options& options);

  /// A write transaction (BEGIN IMMEDIATE ... COMMIT; ROLLBACK when `fn` fails or COMMIT fails).
  Status Write(const std::function<Status(Connection&)>& fn);
  /// A read transaction on a snapshot (BEGIN ... COMMIT) on a pooled reader connection.
  Status Read(const std::function<Status(Connection&)>& fn);
  /// The writer connection without a transaction (migrations manage their own).
  Status WithWriter(const std::function<Status(Connection&)>& fn);

 private:
  explicit Database(Options o) : options_(std::move(o)) {}
  Status RunTxn(Connection& c, const char* begin, const std::function<Status(Connection&)>& fn);
  Options options_;
  std::mutex write_mu_;
  std::unique_ptr<Connection> writer_;  // Guarded by write_mu_
  std::mutex pool_mu_;
  std::condition_variable pool_cv_;
  std::vector<std::unique_ptr<Connection>> idle_;  // Guarded by pool_mu_
  int readers_open_ = 0;                           // Guarded by pool_mu_
};

}  // namespace hdmap::storage::sql
