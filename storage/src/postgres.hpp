// The PostgreSQL engine of the SQL layer (sql.hpp; internal to hdmap_storage), over libpq.
//
//  - a pool of up to `connections` sessions, opened on demand and dropped when the server closes
//    them (the next call opens a new one);
//  - `Write`: BEGIN ISOLATION LEVEL SERIALIZABLE; a transaction the server aborts for a conflict
//    with a concurrent one (SQLSTATE 40001 serialization_failure, 40P01 deadlock_detected) is
//    rolled back and run again from the start, up to `max_write_attempts` times with a short
//    randomised back-off, so every store keeps the one-writer semantics it has on SQLite while
//    any number of processes write at once;
//  - `Read`: REPEATABLE READ, READ ONLY (one snapshot, never aborted for conflicts);
//  - statements are prepared once per session (`?N` rewritten to `$N`, parameter types inferred
//    by the server); values travel as text, blobs as binary (bytea).
//
// Error mapping (PostgresStatus, by SQLSTATE class): 53 (disk full, out of memory, too many
// connections) → RESOURCE_EXHAUSTED, 08 and 57P0x (connection, shutdown) → UNAVAILABLE, 23
// (constraint) → FAILED_PRECONDITION, 40 (conflict, after the retries) → ABORTED, 42501 →
// PERMISSION_DENIED, XX001/XX002 (corrupt data) → DATA_LOSS, else INTERNAL. Messages start with
// "postgres:" and never contain the connection string (it may hold a password).
#pragma once

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "hdmap/core/status.hpp"
#include "sql.hpp"

namespace hdmap::storage::sql {

struct PostgresOptions {
  std::string conninfo;  ///< libpq connection string or URI
  int connections = 8;   ///< pool size, [1, 256]
  int max_write_attempts = 32;
  int64_t connect_timeout_s = 10;
};

/// Opens one session to check the server is reachable. Errors: UNAVAILABLE (cannot connect:
/// the message is libpq's, without the connection string), INVALID_ARGUMENT (options).
Result<std::unique_ptr<Database>> OpenPostgres(const PostgresOptions& options);

/// A session that LISTENs on `channel` and calls `on_notify` (on its own thread) for every
/// NOTIFY there; a lost session is reopened every second, calling `on_notify` once it is back
/// (changes during the gap are not replayed: the callers' polling covers them). Stops when
/// destroyed.
class PgListener {
 public:
  PgListener(PostgresOptions options, std::string channel, std::function<void()> on_notify);
  ~PgListener();
  PgListener(const PgListener&) = delete;
  PgListener& operator=(const PgListener&) = delete;

 private:
  void Run();
  PostgresOptions options_;
  std::string channel_;
  std::function<void()> on_notify_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

/// Status for a SQLSTATE and message (exposed for tests).
Status PostgresStatus(const std::string& sqlstate, const std::string& message);

}  // namespace hdmap::storage::sql
