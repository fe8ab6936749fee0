#include "postgres.hpp"

#include <libpq-fe.h>
#include <poll.h>

#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <optional>
#include <random>
#include <thread>
#include <unordered_map>
#include <vector>

namespace hdmap::storage::sql {

Status PostgresStatus(const std::string& sqlstate, const std::string& message) {
  std::string msg = "postgres: " + message;
  while (!msg.empty() && (msg.back() == '\n' || msg.back() == ' ')) msg.pop_back();
  const std::string cls = sqlstate.substr(0, 2);
  if (cls == "53") return Status::ResourceExhausted(std::move(msg));
  if (cls == "08" || sqlstate.rfind("57P0", 0) == 0) return Status::Unavailable(std::move(msg));
  if (cls == "23") return Status::FailedPrecondition(std::move(msg));
  if (cls == "40") return {StatusCode::kAborted, std::move(msg)};
  if (sqlstate == "42501") return {StatusCode::kPermissionDenied, std::move(msg)};
  if (sqlstate == "XX001" || sqlstate == "XX002") return Status::DataLoss(std::move(msg));
  return Status::Internal(std::move(msg));
}

namespace {

bool Retryable(const std::string& sqlstate) { return sqlstate == "40001" || sqlstate == "40P01"; }

// `?N` and `?` → `$N` outside quoted strings and identifiers; `*max_index` is the largest N.
std::string ToDollarParams(const std::string& sql, int* max_index) {
  std::string out;
  out.reserve(sql.size());
  char quote = 0;
  *max_index = 0;
  for (size_t i = 0; i < sql.size(); ++i) {
    const char c = sql[i];
    if (quote != 0) {
      if (c == quote) quote = 0;
      out.push_back(c);
      continue;
    }
    if (c == '\'' || c == '"') {
      quote = c;
      out.push_back(c);
      continue;
    }
    if (c == '?') {
      // "?N" is parameter N; a bare "?" is the largest so far plus one (SQLite's rule).
      int n = 0;
      size_t j = i + 1;
      while (j < sql.size() && sql[j] >= '0' && sql[j] <= '9') n = n * 10 + (sql[j++] - '0');
      if (j == i + 1) n = *max_index + 1;
      *max_index = std::max(*max_index, n);
      out += '$';
      out += std::to_string(n);
      i = j - 1;
      continue;
    }
    out.push_back(c);
  }
  return out;
}

class PgConnection;

class PgStmt final : public StmtImpl {
 public:
  PgStmt(PgConnection* conn, std::string name, std::string sql, int params)
      : conn_(conn), name_(std::move(name)), sql_(std::move(sql)), values_(params), binary_(params, 0) {}
  ~PgStmt() override { Clear(); }

  Status BindInt(int index, int64_t value) override { return Set(index, std::to_string(value), false); }
  Status BindDouble(int index, double value) override {
    char buf[40];
    std::snprintf(buf, sizeof(buf), "%.17g", value);
    return Set(index, buf, false);
  }
  Status BindText(int index, std::string_view text) override { return Set(index, std::string(text), false); }
  Status BindBlob(int index, std::string_view bytes) override { return Set(index, std::string(bytes), true); }
  Status BindNull(int index) override {
    HDMAP_RETURN_IF_ERROR(CheckIndex(index));
    values_[index - 1].reset();
    return Status::Ok();
  }

  Result<bool> Step() override;

  int64_t Int(int col) const override { return Null(col) ? 0 : std::strtoll(Value(col), nullptr, 10); }
  double Double(int col) const override { return Null(col) ? 0.0 : std::strtod(Value(col), nullptr); }
  std::string Text(int col) const override {
    if (Null(col)) return {};
    return std::string(Value(col), static_cast<size_t>(PQgetlength(result_, row_, col)));
  }
  std::string Blob(int col) const override {
    if (Null(col)) return {};
    size_t n = 0;
    unsigned char* p = PQunescapeBytea(reinterpret_cast<const unsigned char*>(Value(col)), &n);
    if (p == nullptr) return {};
    std::string out(reinterpret_cast<const char*>(p), n);
    PQfreemem(p);
    return out;
  }
  bool IsNull(int col) const override { return Null(col); }
  int Columns() const override { return result_ != nullptr ? PQnfields(result_) : 0; }
  std::string ColumnName(int col) const override {
    const char* n = result_ != nullptr ? PQfname(result_, col) : nullptr;
    return n != nullptr ? n : "";
  }
  ValueKind Kind(int col) const override {
    if (Null(col)) return ValueKind::kNull;
    switch (PQftype(result_, col)) {  // pg_type OIDs
      case 20:                        // int8
      case 21:                        // int2
      case 23:                        // int4
        return ValueKind::kInt;
      case 700:  // float4
      case 701:  // float8
        return ValueKind::kDouble;
      case 17:  // bytea
        return ValueKind::kBlob;
      default:
        return ValueKind::kText;
    }
  }
  void Reset() override {
    Clear();
    for (auto& v : values_) v.reset();
  }

 private:
  Status CheckIndex(int index) const {
    if (index < 1 || index > static_cast<int>(values_.size())) {
      return Status::Internal("postgres: bind $" + std::to_string(index) + " of a statement with " +
                              std::to_string(values_.size()) + " parameters: " + sql_.substr(0, 80));
    }
    return Status::Ok();
  }
  Status Set(int index, std::string value, bool binary) {
    HDMAP_RETURN_IF_ERROR(CheckIndex(index));
    values_[index - 1] = std::move(value);
    binary_[index - 1] = binary ? 1 : 0;
    return Status::Ok();
  }
  bool Null(int col) const {
    return result_ == nullptr || row_ < 0 || row_ >= rows_ || col >= PQnfields(result_) ||
           PQgetisnull(result_, row_, col);
  }
  const char* Value(int col) const { return PQgetvalue(result_, row_, col); }
  void Clear() {
    if (result_ != nullptr) PQclear(result_);
    result_ = nullptr;
    row_ = -1;
    rows_ = 0;
  }

  PgConnection* conn_;
  std::string name_, sql_;
  std::vector<std::optional<std::string>> values_;
  std::vector<int> binary_;
  PGresult* result_ = nullptr;
  int row_ = -1, rows_ = 0;
};

class PgConnection final : public Connection {
 public:
  static Result<std::unique_ptr<PgConnection>> Open(const PostgresOptions& o) {
    const char* keys[] = {"dbname", "connect_timeout", "application_name", "client_encoding", nullptr};
    const std::string timeout = std::to_string(o.connect_timeout_s);
    const char* values[] = {o.conninfo.c_str(), timeout.c_str(), "hdmap", "UTF8", nullptr};
    // expand_dbname = 1: `conninfo` may be a full connection string or URI.
    PGconn* conn = PQconnectdbParams(keys, values, 1);
    if (conn == nullptr) return Status::Unavailable("postgres: cannot allocate a connection");
    if (PQstatus(conn) != CONNECTION_OK) {
      std::string msg = PQerrorMessage(conn);
      PQfinish(conn);
      return PostgresStatus("08006", "cannot connect: " + msg);
    }
    std::unique_ptr<PgConnection> c(new PgConnection(conn));
    // Notices (e.g. "there is no transaction in progress") are not errors: keep them off stderr.
    PQsetNoticeProcessor(
        conn, [](void*, const char*) {}, nullptr);
    HDMAP_RETURN_IF_ERROR(c->Exec("SET client_min_messages = warning"));
    return c;
  }
  ~PgConnection() override {
    cache_.clear();
    PQfinish(conn_);
  }

  Dialect dialect() const override { return Dialect::kPostgres; }
  PGconn* raw() const { return conn_; }  ///< for PgListener

  Status Exec(const char* sql) override {
    PGresult* r = PQexec(conn_, sql);
    Status s = Check(r, sql);
    if (s.ok()) changes_ = std::atoll(PQcmdTuples(r));
    PQclear(r);
    return s;
  }

  Result<Stmt> Prepare(const std::string& sql) override {
    auto it = cache_.find(sql);
    if (it == cache_.end()) {
      int params = 0;
      const std::string text = ToDollarParams(sql, &params);
      const std::string name = "hdmap_" + std::to_string(cache_.size() + 1);
      PGresult* r = PQprepare(conn_, name.c_str(), text.c_str(), 0, nullptr);
      Status s = Check(r, sql);
      PQclear(r);
      HDMAP_RETURN_IF_ERROR(s.WithContext("prepare"));
      it = cache_.emplace(sql, std::make_unique<PgStmt>(this, name, sql, params)).first;
    }
    return Stmt(it->second.get());
  }

  int64_t Changes() const override { return changes_; }

  // Executes a prepared statement (PgStmt::Step). Returns the result (owned by the caller) or an
  // error, recording its SQLSTATE for the transaction's retry decision.
  Result<PGresult*> Execute(const std::string& name, const std::string& sql,
                            const std::vector<std::optional<std::string>>& values, const std::vector<int>& binary) {
    std::vector<const char*> v(values.size());
    std::vector<int> len(values.size());
    for (size_t i = 0; i < values.size(); ++i) {
      v[i] = values[i] ? values[i]->data() : nullptr;
      len[i] = values[i] ? static_cast<int>(values[i]->size()) : 0;
    }
    PGresult* r =
        PQexecPrepared(conn_, name.c_str(), static_cast<int>(values.size()), v.data(), len.data(), binary.data(), 0);
    Status s = Check(r, sql);
    if (!s.ok()) {
      PQclear(r);
      return s;
    }
    changes_ = std::atoll(PQcmdTuples(r));
    return r;
  }

  bool Broken() const { return PQstatus(conn_) != CONNECTION_OK; }
  bool stale = false;  ///< found dead at the start of a transaction (PgDatabase::Txn)
  bool InTransaction() const { return PQtransactionStatus(conn_) != PQTRANS_IDLE; }
  /// Whether a statement since the last call failed with a conflict the transaction may retry.
  bool TakeRetryable() {
    const bool r = retryable_;
    retryable_ = false;
    return r;
  }

 private:
  explicit PgConnection(PGconn* conn) : conn_(conn) {}

  Status Check(PGresult* r, const std::string& sql) {
    const ExecStatusType st = r != nullptr ? PQresultStatus(r) : PGRES_FATAL_ERROR;
    if (st == PGRES_COMMAND_OK || st == PGRES_TUPLES_OK) return Status::Ok();
    std::string sqlstate;
    if (r != nullptr && PQresultErrorField(r, PG_DIAG_SQLSTATE) != nullptr) {
      sqlstate = PQresultErrorField(r, PG_DIAG_SQLSTATE);
    }
    if (Broken()) sqlstate = "08006";
    if (Retryable(sqlstate)) retryable_ = true;
    const char* msg = r != nullptr ? PQresultErrorMessage(r) : PQerrorMessage(conn_);
    return PostgresStatus(sqlstate, sql.substr(0, 100) + ": " + msg);
  }

  PGconn* conn_;
  std::unordered_map<std::string, std::unique_ptr<PgStmt>> cache_;
  int64_t changes_ = 0;
  bool retryable_ = false;
};

Result<bool> PgStmt::Step() {
  if (result_ == nullptr) {
    HDMAP_ASSIGN_OR_RETURN(result_, conn_->Execute(name_, sql_, values_, binary_));
    rows_ = PQntuples(result_);
    row_ = -1;
  }
  if (row_ < rows_) ++row_;
  return row_ < rows_;
}

class PgDatabase final : public Database {
 public:
  explicit PgDatabase(PostgresOptions o) : options_(std::move(o)), rng_(std::random_device{}()) {}

  Dialect dialect() const override { return Dialect::kPostgres; }

  Status Write(const std::function<Status(Connection&)>& fn) override {
    return Retrying("BEGIN ISOLATION LEVEL SERIALIZABLE", fn);
  }

  Status WriteRowLocked(const std::function<Status(Connection&)>& fn) override {
    return Retrying("BEGIN ISOLATION LEVEL READ COMMITTED", fn);  // deadlocks (40P01) are retried
  }

  Status Read(const std::function<Status(Connection&)>& fn) override {
    return WithSession([&](PgConnection& c) { return Txn(c, "BEGIN ISOLATION LEVEL REPEATABLE READ READ ONLY", fn); });
  }

  Status ReadEach(const std::function<Status(Connection&)>& fn) override {
    return WithSession([&](PgConnection& c) {
      Status s = fn(c);
      // A dead pooled session: these reads have no effects and assign their results, so they
      // simply run again on a new session.
      if (!s.ok() && c.Broken()) c.stale = true;
      return s;
    });
  }

  Status WithWriter(const std::function<Status(Connection&)>& fn) override {
    return WithSession([&](PgConnection& c) { return fn(c); });
  }

  Status Check() {
    return WithSession([](PgConnection& c) { return c.Exec("SELECT 1"); });
  }

 private:
  // A transaction run again from the start while the server aborts it for a conflict.
  Status Retrying(const char* begin, const std::function<Status(Connection&)>& fn) {
    Status s;
    for (int attempt = 1;; ++attempt) {
      bool retry = false;
      s = WithSession([&](PgConnection& c) {
        (void)c.TakeRetryable();
        Status t = Txn(c, begin, fn);
        retry = c.TakeRetryable();
        return t;
      });
      if (!retry || attempt >= options_.max_write_attempts) break;
      Backoff(attempt);
    }
    return s;
  }

  static Status Txn(PgConnection& c, const char* begin, const std::function<Status(Connection&)>& fn) {
    Status b = c.Exec(begin);
    if (!b.ok()) {
      // A pooled session the server closed (a restart, an idle timeout) fails at its first
      // statement, before anything was done: WithSession runs the call again on a new one.
      if (c.Broken()) c.stale = true;
      return b;
    }
    Status s = fn(c);
    if (s.ok()) s = c.Exec("COMMIT");
    if (c.InTransaction() && !c.Broken()) (void)c.Exec("ROLLBACK");
    return s;
  }

  // Runs `fn` on a pooled session. A session found dead at the start of a transaction (`stale`)
  // is dropped and `fn` runs again on another, at most once per session the pool can hold (plus
  // one fresh connection), so a server restart costs no failed call once it is back.
  Status WithSession(const std::function<Status(PgConnection&)>& fn) {
    Status s;
    for (int attempt = 0; attempt <= options_.connections; ++attempt) {
      std::unique_ptr<PgConnection> c;
      {
        std::unique_lock<std::mutex> lock(mu_);
        cv_.wait(lock, [&] { return !idle_.empty() || open_ < options_.connections; });
        if (!idle_.empty()) {
          c = std::move(idle_.back());
          idle_.pop_back();
        } else {
          ++open_;
        }
      }
      if (c && c->Broken()) c.reset();
      if (!c) {
        auto opened = PgConnection::Open(options_);
        if (!opened.ok()) {
          Release(nullptr);
          return opened.status();
        }
        c = std::move(opened).value();
      }
      s = fn(*c);
      const bool stale = c->stale;
      Release(c->Broken() ? nullptr : std::move(c));
      if (!stale) return s;
    }
    return s;
  }

  // Returns a session to the pool (null: it was dropped, so a new one may open).
  void Release(std::unique_ptr<PgConnection> c) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (c) {
        idle_.push_back(std::move(c));
      } else {
        --open_;
      }
    }
    cv_.notify_one();
  }

  void Backoff(int attempt) {
    int64_t us;
    {
      std::lock_guard<std::mutex> lock(mu_);
      std::uniform_int_distribution<int64_t> d(0, std::min<int64_t>(50'000, 500LL << std::min(attempt, 7)));
      us = d(rng_);
    }
    std::this_thread::sleep_for(std::chrono::microseconds(us));
  }

  PostgresOptions options_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<std::unique_ptr<PgConnection>> idle_;  // Guarded by mu_
  int open_ = 0;                                     // Guarded by mu_
  std::mt19937_64 rng_;                              // Guarded by mu_
};

}  // namespace

Result<std::unique_ptr<Database>> OpenPostgres(const PostgresOptions& options) {
  if (options.conninfo.empty()) return Status::InvalidArgument("database_url: empty");
  if (options.connections < 1 || options.connections > 256) {
    return Status::InvalidArgument("database_connections: must be in [1, 256]");
  }
  if (options.max_write_attempts < 1) return Status::InvalidArgument("max_write_attempts: must be >= 1");
  auto d = std::make_unique<PgDatabase>(options);
  HDMAP_RETURN_IF_ERROR(d->Check());
  return std::unique_ptr<Database>(std::move(d));
}

PgListener::PgListener(PostgresOptions options, std::string channel, std::function<void()> on_notify)
    : options_(std::move(options)), channel_(std::move(channel)), on_notify_(std::move(on_notify)) {
  thread_ = std::thread([this] { Run(); });
}

PgListener::~PgListener() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
}

void PgListener::Run() {
  bool was_connected = false;
  while (!stop_.load()) {
    auto opened = PgConnection::Open(options_);
    if (!opened.ok() || !(*opened)->Exec(("LISTEN " + channel_).c_str()).ok()) {
      for (int i = 0; i < 20 && !stop_.load(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    std::unique_ptr<PgConnection> c = std::move(opened).value();
    if (was_connected) on_notify_();  // back after a gap: whatever changed meanwhile, look again
    was_connected = true;
    PGconn* conn = c->raw();
    while (!stop_.load()) {
      pollfd p{PQsocket(conn), POLLIN, 0};
      const int r = ::poll(&p, 1, 100);
      if (r < 0 && errno != EINTR) break;
      if (r <= 0) continue;
      if (PQconsumeInput(conn) == 0) break;  // the session is gone: reconnect
      bool any = false;
      while (PGnotify* n = PQnotifies(conn)) {
        any = true;
        PQfreemem(n);
      }
      if (any) on_notify_();
    }
  }
}

}  // namespace hdmap::storage::sql
