#include "hdmap/core/status.hpp"

namespace hdmap {

std::string_view StatusCodeName(StatusCode code) {
  switch (code) {
    case StatusCode::kOk:
      return "OK";
    case StatusCode::kCancelled:
      return "CANCELLED";
    case StatusCode::kUnknown:
      return "UNKNOWN";
    case StatusCode::kInvalidArgument:
      return "INVALID_ARGUMENT";
    case StatusCode::kDeadlineExceeded:
      return "DEADLINE_EXCEEDED";
    case StatusCode::kNotFound:
      return "NOT_FOUND";
    case StatusCode::kAlreadyExists:
      return "ALREADY_EXISTS";
    case StatusCode::kPermissionDenied:
      return "PERMISSION_DENIED";
    case StatusCode::kResourceExhausted:
      return "RESOURCE_EXHAUSTED";
    case StatusCode::kFailedPrecondition:
      return "FAILED_PRECONDITION";
    case StatusCode::kAborted:
      return "ABORTED";
    case StatusCode::kOutOfRange:
      return "OUT_OF_RANGE";
    case StatusCode::kUnimplemented:
      return "UNIMPLEMENTED";
    case StatusCode::kInternal:
      return "INTERNAL";
    case StatusCode::kUnavailable:
      return "UNAVAILABLE";
    case StatusCode::kDataLoss:
      return "DATA_LOSS";
    case StatusCode::kUnauthenticated:
      return "UNAUTHENTICATED";
  }
  return "UNKNOWN";
}

std::string Status::ToString() const {
  if (ok()) return "OK";
  return std::string(StatusCodeName(code_)) + ": " + message_;
}

Status Status::WithContext(std::string_view context) const {
  if (ok()) return *this;
  Status s(code_, std::string(context) + ": " + message_);
  s.detail_ = detail_;
  return s;
}

Status Status::WithDetail(ErrorDetail detail) const {
  if (ok()) return *this;
  Status s = *this;
  s.detail_ = std::make_shared<const ErrorDetail>(std::move(detail));
  return s;
}

Status Status::WithReason(std::string reason) const {
  ErrorDetail d = detail_ ? *detail_ : ErrorDetail{};
  d.reason = std::move(reason);
  return WithDetail(std::move(d));
}

Status Status::WithField(std::string field) const {
  ErrorDetail d = detail_ ? *detail_ : ErrorDetail{};
  d.field = std::move(field);
  return WithDetail(std::move(d));
}

Status Status::WithResource(std::string type, std::string name) const {
  ErrorDetail d = detail_ ? *detail_ : ErrorDetail{};
  d.resource_type = std::move(type);
  d.resource_name = std::move(name);
  return WithDetail(std::move(d));
}

Status Status::WithRetryAfterMs(int64_t ms) const {
  ErrorDetail d = detail_ ? *detail_ : ErrorDetail{};
  d.retry_after_ms = ms;
  return WithDetail(std::move(d));
}

}  // namespace hdmap
