// The SQL layer the stores are written against (internal to hdmap_storage), with two engines:
// SQLite (sqlite.hpp: the embedded default) and PostgreSQL (postgres.hpp: any number of
// processes on any hosts). The stores' SQL is one text for both: placeholders are `?N`
// (1-based; PostgreSQL sees `$N`), booleans are integers 0/1, `ON CONFLICT ... DO NOTHING/UPDATE`
// for upserts, no engine-specific functions. Where an engine needs its own statement (schema,
// job leases), the store asks `Connection::dialect()`.
//
//  - `Stmt`: a borrowed prepared statement: binds by 1-based index, steps, reads columns; reset
//    with its bindings cleared when it goes out of scope. One Stmt per SQL text at a time.
//  - `Connection`: one session, used by one thread at a time.
//  - `Database`: transactions. `Write` runs `fn` in a transaction that sees no concurrent write
//    (SQLite: BEGIN IMMEDIATE behind one writer; PostgreSQL: SERIALIZABLE, and `fn` is run again
//    from the start when the server aborts it for a conflict). So `fn` must only touch the
//    database and assign (never append to) what it returns. `Read` runs `fn` on a consistent
//    snapshot, read-only.
//
// Errors are hdmap::Status: RESOURCE_EXHAUSTED (disk full, out of memory), DATA_LOSS (corrupt),
// UNAVAILABLE (busy, cannot connect, connection lost), FAILED_PRECONDITION (constraint),
// PERMISSION_DENIED, else INTERNAL; messages name the engine and the statement.
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"

namespace hdmap::storage::sql {

enum class Dialect { kSqlite, kPostgres };

/// The type of a value in a result column (SQLite: the stored value's; PostgreSQL: the column's).
enum class ValueKind { kNull, kInt, kDouble, kText, kBlob };

/// What an engine implements behind a Stmt (columns are 0-based, binds 1-based).
class StmtImpl {
 public:
  virtual ~StmtImpl() = default;
  virtual Status BindInt(int index, int64_t value) = 0;
  virtual Status BindDouble(int index, double value) = 0;
  virtual Status BindText(int index, std::string_view text) = 0;
  virtual Status BindBlob(int index, std::string_view bytes) = 0;
  virtual Status BindNull(int index) = 0;
  virtual Result<bool> Step() = 0;
  virtual int64_t Int(int col) const = 0;
  virtual double Double(int col) const = 0;
  virtual std::string Text(int col) const = 0;
  virtual std::string Blob(int col) const = 0;
  virtual bool IsNull(int col) const = 0;
  /// Columns of the current result (after a Step), their names and value kinds.
  virtual int Columns() const = 0;
  virtual std::string ColumnName(int col) const = 0;
  virtual ValueKind Kind(int col) const = 0;
  /// Back to unexecuted, bindings cleared.
  virtual void Reset() = 0;
};

class Stmt {
 public:
  explicit Stmt(StmtImpl* impl) : impl_(impl) {}
  Stmt(Stmt&& o) noexcept : impl_(o.impl_), bind_status_(std::move(o.bind_status_)) { o.impl_ = nullptr; }
  Stmt(const Stmt&) = delete;
  Stmt& operator=(const Stmt&) = delete;
  Stmt& operator=(Stmt&&) = delete;
  ~Stmt() {
    if (impl_ != nullptr) impl_->Reset();
  }

  Stmt& Bind(int index, int64_t value) { return Note(impl_->BindInt(index, value)); }
  Stmt& Bind(int index, uint64_t value) {  ///< stored as int64; values ≥ 2^63 are a bind error
    if (value > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
      return Note(Status::InvalidArgument("value " + std::to_string(value) + " out of range"));
    }
    return Bind(index, static_cast<int64_t>(value));
  }
  Stmt& Bind(int index, int value) { return Bind(index, static_cast<int64_t>(value)); }
  Stmt& Bind(int index, uint32_t value) { return Bind(index, static_cast<int64_t>(value)); }
  Stmt& Bind(int index, bool value) { return Bind(index, static_cast<int64_t>(value ? 1 : 0)); }
  Stmt& Bind(int index, double value) { return Note(impl_->BindDouble(index, value)); }
  Stmt& Bind(int index, std::string_view text) { return Note(impl_->BindText(index, text)); }
  Stmt& Bind(int index, const char* text) { return Bind(index, std::string_view(text)); }
  Stmt& Bind(int index, const std::string& text) { return Bind(index, std::string_view(text)); }
  Stmt& BindBlob(int index, std::string_view bytes) { return Note(impl_->BindBlob(index, bytes)); }
  Stmt& BindNull(int index) { return Note(impl_->BindNull(index)); }

  /// One step: true when a row is available, false when done (the first step executes).
  Result<bool> Step() {
    if (!bind_status_.ok()) return bind_status_;
    return impl_->Step();
  }
  /// Executes a statement that returns no rows (INSERT/UPDATE/DELETE).
  Status Run() {
    HDMAP_ASSIGN_OR_RETURN(bool row, Step());
    (void)row;
    return Status::Ok();
  }

  int64_t Int(int col) const { return impl_->Int(col); }
  uint64_t UInt(int col) const {  ///< negative values read as 0
    const int64_t v = impl_->Int(col);
    return v < 0 ? 0 : static_cast<uint64_t>(v);
  }
  double Double(int col) const { return impl_->Double(col); }
  std::string Text(int col) const { return impl_->Text(col); }
  std::string Blob(int col) const { return impl_->Blob(col); }
  bool IsNull(int col) const { return impl_->IsNull(col); }
  int Columns() const { return impl_->Columns(); }
  std::string ColumnName(int col) const { return impl_->ColumnName(col); }
  ValueKind Kind(int col) const { return impl_->Kind(col); }

 private:
  Stmt& Note(Status s) {
    if (!s.ok() && bind_status_.ok()) bind_status_ = std::move(s);
    return *this;
  }
  StmtImpl* impl_;
  Status bind_status_;
};

class Connection {
 public:
  virtual ~Connection() = default;
  virtual Dialect dialect() const = 0;
  /// Runs one or more statements without parameters or results.
  virtual Status Exec(const char* sql) = 0;
  /// A cached prepared statement for this SQL text.
  virtual Result<Stmt> Prepare(const std::string& sql) = 0;
  /// Rows changed by the last INSERT/UPDATE/DELETE.
  virtual int64_t Changes() const = 0;
};

class Database {
 public:
  virtual ~Database() = default;
  virtual Dialect dialect() const = 0;
  /// A write transaction, committed when `fn` succeeds, rolled back otherwise (see the file comment:
  /// `fn` may run more than once).
  virtual Status Write(const std::function<Status(Connection&)>& fn) = 0;
  /// A write transaction whose statements each see the latest committed rows and serialise only
  /// on the rows they lock (PostgreSQL READ COMMITTED, for `SELECT ... FOR UPDATE SKIP LOCKED`
  /// queues; never retried). On SQLite the same as Write.
  virtual Status WriteRowLocked(const std::function<Status(Connection&)>& fn) = 0;
  /// A read-only transaction on a snapshot.
  virtual Status Read(const std::function<Status(Connection&)>& fn) = 0;
  /// Reads whose statements need not share a snapshot: each sees the latest committed state on
  /// its own (a lookup of one row, with a second query only to word an error). PostgreSQL runs
  /// them outside a transaction: one round trip per statement instead of BEGIN + it + COMMIT. On
  /// SQLite the same as Read.
  virtual Status ReadEach(const std::function<Status(Connection&)>& fn) = 0;
  /// A connection without a transaction (migrations manage their own).
  virtual Status WithWriter(const std::function<Status(Connection&)>& fn) = 0;
};

}  // namespace hdmap::storage::sql
