// A minimal S3 client for the object-store blob backend (internal to hdmap_storage): PUT, GET,
// HEAD and DELETE of whole objects in one bucket, over libcurl with AWS Signature V4
// (CURLOPT_AWS_SIGV4). Works with AWS S3 and S3-compatible servers (MinIO, Ceph RGW, Swift's
// s3api; the tests run Swift).
//
//  - PUT sends the payload's SHA-256 as x-amz-content-sha256, which is signed, so the server
//    rejects bytes damaged on the way; a PUT that returned OK is durable (S3's contract).
//  - Path-style URLs (endpoint/bucket/key) by default; virtual-host style (bucket.host/key) when
//    `path_style` is false.
//  - Transient failures (connection errors, 5xx, 429/503 SlowDown) are retried up to `attempts`
//    times with exponential back-off; every request is idempotent here (whole-object PUTs of
//    content-addressed keys).
//
// Errors: NOT_FOUND (404), PERMISSION_DENIED (401/403: wrong key or secret, signature mismatch),
// RESOURCE_EXHAUSTED (507, EntityTooLarge), UNAVAILABLE (cannot connect, timeouts, 5xx after the
// retries), INTERNAL (other statuses; the message carries the S3 error code). Messages name the
// bucket and key, never the secret.
// Thread safety: every method may be called concurrently.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::storage::s3 {

using storage::S3Config;

class Client {
 public:
  /// Checks the settings (endpoint http(s)://, bucket name rules, credentials, timeout, attempts).
  /// `prefix` and `create_bucket` are the store's business, not the client's. Errors:
  /// INVALID_ARGUMENT.
  static Result<Client> Create(S3Config options);

  /// Whether the bucket is reachable with these credentials (HEAD bucket). Errors as above
  /// (NOT_FOUND: no such bucket).
  Status CheckBucket() const;
  /// PUT bucket (idempotent: an existing bucket of ours is fine).
  Status CreateBucket() const;
  Status Put(const std::string& key, std::string_view bytes, const std::string& sha256_hex) const;
  /// The object's bytes; RESOURCE_EXHAUSTED when it is larger than `max_bytes`.
  Result<std::string> Get(const std::string& key, uint64_t max_bytes) const;
  /// The object's size, or nullopt when it does not exist.
  Result<std::optional<uint64_t>> Head(const std::string& key) const;
  Status Delete(const std::string& key) const;

  const S3Config& options() const { return o_; }

 private:
  explicit Client(S3Config o) : o_(std::move(o)) {}
  struct Response {
    long http = 0;
    std::string body;
    uint64_t content_length = 0;
  };
  // One request with retries. `key` empty: the bucket itself.
  Result<Response> Request(const char* method, const std::string& key, std::string_view body,
                           const std::string& payload_sha256, uint64_t max_bytes) const;
  std::string Url(const std::string& key) const;
  Status ToStatus(const Response& r, const char* method, const std::string& key) const;
  S3Config o_;
};

}  // namespace hdmap::storage::s3
