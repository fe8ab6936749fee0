/// @file error_details.hpp
/// @brief hdmap's error model on the wire: a Status's ErrorDetail <-> the google.rpc.Status bytes
/// that gRPC sends in its `grpc-status-details-bin` trailer (grpc::Status::error_details()).
///
/// Encoding (docs/api.md "Errors"): the code and message, then
///  - ErrorInfo always: reason (the detail's, else the code's name, e.g. "NOT_FOUND"), domain
///    kErrorDomain, metadata "field" / "resource_type" / "resource_name" when set;
///  - BadRequest with one field violation when a field is named;
///  - ResourceInfo when a resource is named;
///  - RetryInfo on UNAVAILABLE and RESOURCE_EXHAUSTED: the detail's delay, else the default.
/// Decoding reads untrusted bytes: anything that is not such a Status gives nullopt, never a crash.
/// Thread-safe (pure functions).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"

namespace hdmap::errordetails {

inline constexpr std::string_view kErrorDomain = "hdmap.v1";

/// The google.rpc.Status bytes of a non-OK status ("" for OK).
std::string Encode(const Status& s, int64_t default_retry_ms = 1000);

/// The detail in such bytes; nullopt when empty or undecodable. `code` is set from the bytes too.
std::optional<ErrorDetail> Decode(std::string_view bytes, int* code = nullptr);

}  // namespace hdmap::errordetails
