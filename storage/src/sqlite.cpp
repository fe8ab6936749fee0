#include "sqlite.hpp"

#include <sqlite3.h>

#include <algorithm>
#include <limits>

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

Stmt::~Stmt() {
  if (stmt_ != nullptr) {
    sqlite3_reset(stmt_);
    sqlite3_clear_bindings(stmt_);
  }
}

void Stmt::NoteBind(int rc, int index) {
  if (rc != SQLITE_OK && bind_status_.ok()) {
    bind_status_ = SqliteStatus(rc, db_, "bind ?" + std::to_string(index) + " of " + std::string(sql_));
  }
}

Stmt& Stmt::Bind(int index, int64_t value) {
  NoteBind(sqlite3_bind_int64(stmt_, index, value), index);
  return *this;
}

Stmt& Stmt::Bind(int index, uint64_t value) {
  if (value > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
    if (bind_status_.ok()) bind_status_ = Status::InvalidArgument("value " + std::to_string(value) + " out of range");
    return *this;
  }
  return Bind(index, static_cast<int64_t>(value));
}

Stmt& Stmt::Bind(int index, double value) {
  NoteBind(sqlite3_bind_double(stmt_, index, value), index);
  return *this;
}

Stmt& Stmt::Bind(int index, std::string_view text) {
  NoteBind(sqlite3_bind_text64(stmt_, index, text.data(), text.size(), SQLITE_TRANSIENT, SQLITE_UTF8), index);
  return *this;
}

Stmt& Stmt::BindBlob(int index, std::string_view bytes) {
  // A zero-length blob, not NULL (sqlite3_bind_blob with a null pointer binds NULL).
  if (bytes.empty()) {
    NoteBind(sqlite3_bind_zeroblob(stmt_, index, 0), index);
  } else {
    NoteBind(sqlite3_bind_blob64(stmt_, index, bytes.data(), bytes.size(), SQLITE_TRANSIENT), index);
  }
  return *this;
}

Stmt& Stmt::BindNull(int index) {
  NoteBind(sqlite3_bind_null(stmt_, index), index);
  return *this;
}

Result<bool> Stmt::Step() {
  if (!bind_status_.ok()) return bind_status_;
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return SqliteStatus(rc, db_, sql_);
}

Status Stmt::Run() {
  HDMAP_ASSIGN_OR_RETURN(bool row, Step());
  (void)row;
  return Status::Ok();
}

int64_t Stmt::Int(int col) const { return sqlite3_column_int64(stmt_, col); }

uint64_t Stmt::UInt(int col) const {
  const int64_t v = sqlite3_column_int64(stmt_, col);
  return v < 0 ? 0 : static_cast<uint64_t>(v);
}

double Stmt::Double(int col) const { return sqlite3_column_double(stmt_, col); }

std::string Stmt::Text(int col) const {
  const unsigned char* p = sqlite3_column_text(stmt_, col);
  if (p == nullptr) return {};
  return std::string(reinterpret_cast<const char*>(p), static_cast<size_t>(sqlite3_column_bytes(stmt_, col)));
}

std::string Stmt::Blob(int col) const {
  const void* p = sqlite3_column_blob(stmt_, col);
  if (p == nullptr) return {};
  return std::string(static_cast<const char*>(p), static_cast<size_t>(sqlite3_column_bytes(stmt_, col)));
}

bool Stmt::IsNull(int col) const { return sqlite3_column_type(stmt_, col) == SQLITE_NULL; }

// ------------------------------------------------------------------------------------ Connection

Result<std::unique_ptr<Connection>> Connection::Open(const Options& options) {
  sqlite3* db = nullptr;
  const int flags = SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX | SQLITE_OPEN_EXRESCODE;
  const int rc = sqlite3_open_v2(options.path.c_str(), &db, flags, nullptr);
  if (rc != SQLITE_OK) {
    Status s = SqliteStatus(rc, db, "open " + options.path);
    sqlite3_close_v2(db);
    if (s.code() != StatusCode::kDataLoss) return Status::Unavailable(s.message());
    return s;
  }
  std::unique_ptr<Connection> c(new Connection(db));
  sqlite3_busy_timeout(db, static_cast<int>(std::min<int64_t>(options.busy_timeout_ms, 1 << 30)));
  // The first statement reads the header: a file that is not a database fails here (DATA_LOSS).
  {
    HDMAP_ASSIGN_OR_RETURN(Stmt s, c->Prepare("PRAGMA journal_mode=WAL"));
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row || s.Text(0) != "wal") {
      return Status::Unavailable("sqlite: " + options.path + ": cannot switch to WAL journal mode (got '" +
                                 (row ? s.Text(0) : std::string()) + "')");
    }
  }
  // synchronous=FULL: each commit fsyncs the WAL, so a commit that returned survives power loss.
  HDMAP_RETURN_IF_ERROR(c->Exec(options.fsync ? "PRAGMA synchronous=FULL" : "PRAGMA synchronous=OFF"));
  HDMAP_RETURN_IF_ERROR(c->Exec("PRAGMA foreign_keys=ON"));
  if (options.query_only) HDMAP_RETURN_IF_ERROR(c->Exec("PRAGMA query_only=ON"));
  return c;
}

Connection::~Connection() {
  for (auto& [sql, stmt] : cache_) sqlite3_finalize(stmt);
  sqlite3_close_v2(db_);
}

Status Connection::Exec(const char* sql) {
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

Result<Stmt> Connection::Prepare(const std::string& sql) {
  auto it = cache_.find(sql);
  if (it == cache_.end()) {
    sqlite3_stmt* stmt = nullptr;
    const int rc =
        sqlite3_prepare_v3(db_, sql.c_str(), static_cast<int>(sql.size()), SQLITE_PREPARE_PERSISTENT, &stmt, nullptr);
    if (rc != SQLITE_OK) return SqliteStatus(rc, db_, "prepare " + sql);
    it = cache_.emplace(sql, stmt).first;
  }
  return Stmt(db_, it->second, it->first.c_str());
}

int64_t Connection::Changes() const { return sqlite3_changes64(db_); }

// -------------------------------------------------------------------------------------- Database

Result<std::unique_ptr<Database>> Database::Open(const Options& options) {
  std::unique_ptr<Database> d(new Database(options));
  HDMAP_ASSIGN_OR_RETURN(d->writer_, Connection::Open(options.connection));
  return d;
}

Status Database::RunTxn(Connection& c, const char* begin, const std::function<Status(Connection&)>& fn) {
  HDMAP_RETURN_IF_ERROR(c.Exec(begin));
  Status s = fn(c);
  if (s.ok()) s = c.Exec("COMMIT");
  if (!s.ok() && !sqlite3_get_autocommit(c.raw())) (void)c.Exec("ROLLBACK");
  return s;
}

Status Database::Write(const std::function<Status(Connection&)>& fn) {
  std::lock_guard<std::mutex> lock(write_mu_);
  return RunTxn(*writer_, "BEGIN IMMEDIATE", fn);
}

Status Database::WithWriter(const std::function<Status(Connection&)>& fn) {
  std::lock_guard<std::mutex> lock(write_mu_);
  return fn(*writer_);
}

Status Database::Read(const std::function<Status(Connection&)>& fn) {
  if (options_.read_connections <= 0) {
    std::lock_guard<std::mutex> lock(write_mu_);
    return RunTxn(*writer_, "BEGIN", fn);
  }
  std::unique_ptr<Connection> c;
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
    Connection::Options o = options_.connection;
    o.query_only = true;
    auto opened = Connection::Open(o);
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

}  // namespace hdmap::storage::sql
