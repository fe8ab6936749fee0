#include "sqlite.hpp"

#include <sqlite3.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <vector>

namespace hdmap::storage::sql {

Status SqliteStatus(int rc, sqlite3* db, std::string_view context) {
  std::string msg = "sqlite: " + std::string(context) + ": ";
  msg += (db != nullptr && sqlite3_errcode(db) == rc) ? sqlite3_errmsg(db) : sqlite3_errstr(rc);
  switch (rc & 0xff) {
    case SQLITE_FULL:
    case SQLITE_NOMEM:
      return Status::ResourceExhausted(std::move(msg));
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return Status::DataLoss(std::move(msg));
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
    case SQLITE_CANTOPEN:
      return Status::Unavailable(std::move(msg));
    case SQLITE_CONSTRAINT:
      return Status::FailedPrecondition(std::move(msg));
    case SQLITE_READONLY:
    case SQLITE_PERM:
    case SQLITE_AUTH:
      return {StatusCode::kPermissionDenied, std::move(msg)};
    default:
      return Status::Internal(std::move(msg));
  }
}

// ------------------------------------------------------------------------------------------ Stmt

namespace {

class SqliteStmt final : public StmtImpl {
 public:
  SqliteStmt(sqlite3* db, sqlite3_stmt* stmt, const char* sql) : db_(db), stmt_(stmt), sql_(sql) {}

  Status BindInt(int index, int64_t value) override { return Check(sqlite3_bind_int64(stmt_, index, value), index); }
  Status BindDouble(int index, double value) override { return Check(sqlite3_bind_double(stmt_, index, value), index); }
  Status BindText(int index, std::string_view text) override {
    return Check(sqlite3_bind_text64(stmt_, index, text.data(), text.size(), SQLITE_TRANSIENT, SQLITE_UTF8), index);
  }
  Status BindBlob(int index, std::string_view bytes) override {
    // A zero-length blob, not NULL (sqlite3_bind_blob with a null pointer binds NULL).
    if (bytes.empty()) return Check(sqlite3_bind_zeroblob(stmt_, index, 0), index);
    return Check(sqlite3_bind_blob64(stmt_, index, bytes.data(), bytes.size(), SQLITE_TRANSIENT), index);
  }
  Status BindNull(int index) override { return Check(sqlite3_bind_null(stmt_, index), index); }

  Result<bool> Step() override {
    const int rc = sqlite3_step(stmt_);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    return SqliteStatus(rc, db_, sql_);
  }

  int64_t Int(int col) const override { return sqlite3_column_int64(stmt_, col); }
  double Double(int col) const override { return sqlite3_column_double(stmt_, col); }
  std::string Text(int col) const override {
    const unsigned char* p = sqlite3_column_text(stmt_, col);
    if (p == nullptr) return {};
    return std::string(reinterpret_cast<const char*>(p), static_cast<size_t>(sqlite3_column_bytes(stmt_, col)));
  }
  std::string Blob(int col) const override {
    const void* p = sqlite3_column_blob(stmt_, col);
    if (p == nullptr) return {};
    return std::string(static_cast<const char*>(p), static_cast<size_t>(sqlite3_column_bytes(stmt_, col)));
  }
  bool IsNull(int col) const override { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }
  int Columns() const override { return sqlite3_column_count(stmt_); }
  std::string ColumnName(int col) const override {
    const char* n = sqlite3_column_name(stmt_, col);
    return n != nullptr ? n : "";
  }
  ValueKind Kind(int col) const override {
    switch (sqlite3_column_type(stmt_, col)) {
      case SQLITE_INTEGER:
        return ValueKind::kInt;
      case SQLITE_FLOAT:
        return ValueKind::kDouble;
      case SQLITE_TEXT:
        return ValueKind::kText;
      case SQLITE_BLOB:
        return ValueKind::kBlob;
      default:
        return ValueKind::kNull;
    }
  }
  void Reset() override {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }
  void Finalize() { sqlite3_finalize(stmt_); }

 private:
  Status Check(int rc, int index) {
    if (rc == SQLITE_OK) return Status::Ok();
    return SqliteStatus(rc, db_, "bind ?" + std::to_string(index) + " of " + std::string(sql_));
  }
  sqlite3* db_;
  sqlite3_stmt* stmt_;
  const char* sql_;
};

// ------------------------------------------------------------------------------------ Connection

class SqliteConnection final : public Connection {
 public:
  struct Options {
    std::string path;
    bool fsync = true;
    int64_t busy_timeout_ms = 5000;
    bool query_only = false;
  };

  static Result<std::unique_ptr<SqliteConnection>> Open(const Options& options) {
    sqlite3* db = nullptr;
    const int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX | SQLITE_OPEN_EXRESCODE;
    const int rc = sqlite3_open_v2(options.path.c_str(), &db, flags, nullptr);
    if (rc != SQLITE_OK) {
      Status s = SqliteStatus(rc, db, "open " + options.path);
      sqlite3_close_v2(db);
      if (s.code() != StatusCode::kDataLoss) return Status::Unavailable(s.message());
      return s;
    }
    std::unique_ptr<SqliteConnection> c(new SqliteConnection(db));
    sqlite3_busy_timeout(db, static_cast<int>(std::min<int64_t>(options.busy_timeout_ms, 1 << 30)));
    // The first statement reads the header: a file that is not a database fails here (DATA_LOSS).
    // Switching a fresh file to WAL takes an exclusive lock and can be SQLITE_BUSY at once, without
    // the busy handler, while other processes open the same store: retried within the timeout.
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::milliseconds(options.busy_timeout_ms);
    while (true) {
      HDMAP_ASSIGN_OR_RETURN(Stmt s, c->Prepare("PRAGMA journal_mode=WAL"));
      Result<bool> row = s.Step();
      if (!row.ok() && row.status().code() == StatusCode::kUnavailable && std::chrono::steady_clock::now() < give_up) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
        continue;
      }
      HDMAP_RETURN_IF_ERROR(row.status());
      if (!*row || s.Text(0) != "wal") {
        return Status::Unavailable("sqlite: " + options.path + ": cannot switch to WAL journal mode (got '" +
                                   (*row ? s.Text(0) : std::string()) + "')");
      }
      break;
    }
    // synchronous=FULL: each commit fsyncs the WAL, so a commit that returned survives power loss.
    HDMAP_RETURN_IF_ERROR(c->Exec(options.fsync ? "PRAGMA synchronous=FULL" : "PRAGMA synchronous=OFF"));
    HDMAP_RETURN_IF_ERROR(c->Exec("PRAGMA foreign_keys=ON"));
    if (options.query_only) HDMAP_RETURN_IF_ERROR(c->Exec("PRAGMA query_only=ON"));
    return c;
  }

  ~SqliteConnection() override {
    for (auto& [sql, stmt] : cache_) stmt->Finalize();
    sqlite3_close_v2(db_);
  }

  Dialect dialect() const override { return Dialect::kSqlite; }

  Status Exec(const char* sql) override {
    char* err = nullptr;
    const int rc = sqlite3_exec(db_, sql, nullptr, nullptr, &err);
    if (rc != SQLITE_OK) {
      std::string msg = err != nullptr ? err : sqlite3_errstr(rc);
      sqlite3_free(err);
      Status s = SqliteStatus(rc, nullptr, sql);
      return {s.code(), "sqlite: " + std::string(sql).substr(0, 80) + ": " + msg};
    }
    return Status::Ok();
  }

  Result<Stmt> Prepare(const std::string& sql) override {
    auto it = cache_.find(sql);
    if (it == cache_.end()) {
      sqlite3_stmt* stmt = nullptr;
      const int rc =
          sqlite3_prepare_v3(db_, sql.c_str(), static_cast<int>(sql.size()), SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
      if (rc != SQLITE_OK) return SqliteStatus(rc, db_, "prepare " + sql);
      it = cache_.emplace(sql, nullptr).first;
      it->second = std::make_unique<SqliteStmt>(db_, stmt, it->first.c_str());
    }
    return Stmt(it->second.get());
  }

  int64_t Changes() const override { return sqlite3_changes64(db_); }
  bool InTransaction() const { return !sqlite3_get_autocommit(db_); }

 private:
  explicit SqliteConnection(sqlite3* db) : db_(db) {}
  sqlite3* db_;
  std::unordered_map<std::string, std::unique_ptr<SqliteStmt>> cache_;
};

// -------------------------------------------------------------------------------------- Database

class SqliteDatabase final : public Database {
 public:
  explicit SqliteDatabase(SqliteOptions o) : options_(std::move(o)) {}

  Status OpenWriter() {
    HDMAP_ASSIGN_OR_RETURN(writer_, SqliteConnection::Open(ConnectionOptions(false)));
    return Status::Ok();
  }

  Dialect dialect() const override { return Dialect::kSqlite; }

  Status Write(const std::function<Status(Connection&)>& fn) override {
    std::lock_guard<std::mutex> lock(write_mu_);
    return RunTxn(*writer_, "BEGIN IMMEDIATE", fn);
  }

  Status WriteRowLocked(const std::function<Status(Connection&)>& fn) override { return Write(fn); }
  Status ReadEach(const std::function<Status(Connection&)>& fn) override { return Read(fn); }

  Status WithWriter(const std::function<Status(Connection&)>& fn) override {
    std::lock_guard<std::mutex> lock(write_mu_);
    return fn(*writer_);
  }

  Status Read(const std::function<Status(Connection&)>& fn) override {
    if (options_.read_connections <= 0) {
      std::lock_guard<std::mutex> lock(write_mu_);
      return RunTxn(*writer_, "BEGIN", fn);
    }
    std::unique_ptr<SqliteConnection> c;
    {
      std::unique_lock<std::mutex> lock(pool_mu_);
      pool_cv_.wait(lock, [&] { return !idle_.empty() || readers_open_ < options_.read_connections; });
      if (!idle_.empty()) {
        c = std::move(idle_.back());
        idle_.pop_back();
      } else {
        ++readers_open_;
      }
    }
    if (!c) {
      auto opened = SqliteConnection::Open(ConnectionOptions(true));
      if (!opened.ok()) {
        std::lock_guard<std::mutex> lock(pool_mu_);
        --readers_open_;
        pool_cv_.notify_one();
        return opened.status();
      }
      c = std::move(opened).value();
    }
    Status s = RunTxn(*c, "BEGIN", fn);
    {
      std::lock_guard<std::mutex> lock(pool_mu_);
      idle_.push_back(std::move(c));
    }
    pool_cv_.notify_one();
    return s;
  }

 private:
  SqliteConnection::Options ConnectionOptions(bool query_only) const {
    SqliteConnection::Options o;
    o.path = options_.path;
    o.fsync = options_.fsync;
    o.busy_timeout_ms = options_.busy_timeout_ms;
    o.query_only = query_only;
    return o;
  }

  static Status RunTxn(SqliteConnection& c, const char* begin, const std::function<Status(Connection&)>& fn) {
    HDMAP_RETURN_IF_ERROR(c.Exec(begin));
    Status s = fn(c);
    if (s.ok()) s = c.Exec("COMMIT");
    if (!s.ok() && c.InTransaction()) (void)c.Exec("ROLLBACK");
    return s;
  }

  SqliteOptions options_;
  std::mutex write_mu_;
  std::unique_ptr<SqliteConnection> writer_;  // Guarded by write_mu_
  std::mutex pool_mu_;
  std::condition_variable pool_cv_;
  std::vector<std::unique_ptr<SqliteConnection>> idle_;  // Guarded by pool_mu_
  int readers_open_ = 0;                                 // Guarded by pool_mu_
};

}  // namespace

Result<std::unique_ptr<Database>> OpenSqlite(const SqliteOptions& options) {
  auto d = std::make_unique<SqliteDatabase>(options);
  HDMAP_RETURN_IF_ERROR(d->OpenWriter());
  return std::unique_ptr<Database>(std::move(d));
}

}  // namespace hdmap::storage::sql
