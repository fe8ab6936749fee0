/// @file status.hpp
/// @brief `hdmap::Status` and `hdmap::Result<T>`: error values used across every hdmap module.
///
/// Codes are a subset of gRPC's canonical codes, so the server maps a Status to a grpc::Status in
/// one function. Bad input returns a Status; algorithmic outcomes (an alignment that did not
/// converge) are values, not errors. Nothing in hdmap throws across a module boundary.
///
/// @code
///   hdmap::Result<Scan> LoadScan(const std::string& path);
///   hdmap::Status Run() {
///     HDMAP_ASSIGN_OR_RETURN(Scan scan, LoadScan("a.pcd"));
///     HDMAP_RETURN_IF_ERROR(Check(scan));
///     return hdmap::Status::Ok();
///   }
/// @endcode
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>

namespace hdmap {

enum class StatusCode : int {
  kOk = 0,
  kCancelled = 1,
  kUnknown = 2,
  kInvalidArgument = 3,
  kDeadlineExceeded = 4,
  kNotFound = 5,
  kAlreadyExists = 6,
  kPermissionDenied = 7,
  kResourceExhausted = 8,
  kFailedPrecondition = 9,
  kAborted = 10,
  kOutOfRange = 11,
  kUnimplemented = 12,
  kInternal = 13,
  kUnavailable = 14,
  kDataLoss = 15,
  kUnauthenticated = 16,
};

/// Name of a code as gRPC spells it ("INVALID_ARGUMENT").
std::string_view StatusCodeName(StatusCode code);

/// Machine-readable parts of an error, all optional. The server sends them as google.rpc.Status
/// details (ErrorInfo, BadRequest, ResourceInfo, RetryInfo: docs/api.md "Errors"); the client
/// library decodes them back.
struct ErrorDetail {
  std::string reason;          ///< stable UPPER_SNAKE_CASE cause (ErrorInfo.reason); "" = the code's name
  std::string field;           ///< the request field at fault (BadRequest), e.g. "region.map_box.min_x"
  std::string resource_type;   ///< what was not found or exists already (ResourceInfo), e.g. "map"
  std::string resource_name;   ///< its id
  int64_t retry_after_ms = 0;  ///< when a retry may succeed (RetryInfo); 0 = not said
  bool operator==(const ErrorDetail&) const = default;
};

class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message) : code_(code), message_(std::move(message)) {}

  static Status Ok() { return {}; }
  static Status InvalidArgument(std::string m) { return {StatusCode::kInvalidArgument, std::move(m)}; }
  static Status NotFound(std::string m) { return {StatusCode::kNotFound, std::move(m)}; }
  static Status AlreadyExists(std::string m) { return {StatusCode::kAlreadyExists, std::move(m)}; }
  static Status FailedPrecondition(std::string m) { return {StatusCode::kFailedPrecondition, std::move(m)}; }
  static Status OutOfRange(std::string m) { return {StatusCode::kOutOfRange, std::move(m)}; }
  static Status DataLoss(std::string m) { return {StatusCode::kDataLoss, std::move(m)}; }
  static Status Internal(std::string m) { return {StatusCode::kInternal, std::move(m)}; }
  static Status Unavailable(std::string m) { return {StatusCode::kUnavailable, std::move(m)}; }
  static Status Cancelled(std::string m) { return {StatusCode::kCancelled, std::move(m)}; }
  static Status ResourceExhausted(std::string m) { return {StatusCode::kResourceExhausted, std::move(m)}; }
  static Status Unimplemented(std::string m) { return {StatusCode::kUnimplemented, std::move(m)}; }

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  /// "INVALID_ARGUMENT: message" (or "OK").
  std::string ToString() const;
  /// Returns a copy whose message is "context: message" (no-op on OK). Keeps the detail.
  Status WithContext(std::string_view context) const;

  /// The error's detail, or nullptr when none was attached.
  const ErrorDetail* detail() const { return detail_.get(); }
  /// Copies with one part of the detail set (no-op on OK).
  Status WithReason(std::string reason) const;
  Status WithField(std::string field) const;
  Status WithResource(std::string type, std::string name) const;
  Status WithRetryAfterMs(int64_t ms) const;
  Status WithDetail(ErrorDetail detail) const;

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
  std::shared_ptr<const ErrorDetail> detail_;  // immutable once shared: copies stay cheap
};

/// A value or an error Status. Accessing value() of an error aborts (a programming error).
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : value_(std::move(value)) {}         // NOLINT(google-explicit-constructor)
  Result(Status status) : status_(std::move(status)) {  // NOLINT(google-explicit-constructor)
    if (status_.ok()) status_ = Status::Internal("Result constructed from an OK status");
  }

  bool ok() const { return value_.has_value(); }
  const Status& status() const { return status_; }

  const T& value() const& {
    CheckOk();
    return *value_;
  }
  T& value() & {
    CheckOk();
    return *value_;
  }
  T&& value() && {
    CheckOk();
    return std::move(*value_);
  }
  const T& operator*() const& { return value(); }
  T& operator*() & { return value(); }
  const T* operator->() const { return &value(); }
  T* operator->() { return &value(); }

 private:
  void CheckOk() const {
    if (!value_) {
      std::fprintf(stderr, "hdmap: value() of an error Result: %s\n", status_.ToString().c_str());
      std::abort();
    }
  }
  std::optional<T> value_;
  Status status_;
};

}  // namespace hdmap

#define HDMAP_CONCAT_INNER(a, b) a##b
#define HDMAP_CONCAT(a, b) HDMAP_CONCAT_INNER(a, b)

/// Returns the Status from the enclosing function if `expr` is not OK.
#define HDMAP_RETURN_IF_ERROR(expr)                \
  do {                                             \
    ::hdmap::Status hdmap_status_ = (expr);        \
    if (!hdmap_status_.ok()) return hdmap_status_; \
  } while (false)

#define HDMAP_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                                \
  if (!tmp.ok()) return tmp.status();               \
  lhs = std::move(tmp).value()

/// `HDMAP_ASSIGN_OR_RETURN(T x, ResultExpr)`: unwraps the value or returns the error.
#define HDMAP_ASSIGN_OR_RETURN(lhs, expr) HDMAP_ASSIGN_OR_RETURN_IMPL(HDMAP_CONCAT(hdmap_result_, __LINE__), lhs, expr)

/// Broken invariants only (never input a network, disk or upload can trigger): abort with a message.
#define HDMAP_CHECK(cond)                                                                    \
  do {                                                                                       \
    if (!(cond)) {                                                                           \
      std::fprintf(stderr, "hdmap: check failed at %s:%d: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                          \
    }                                                                                        \
  } while (false)
