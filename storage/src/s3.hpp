// A minimal S3 client for the object-store blob backend (internal to hdmap_storage): PUT, GET,
// HEAD and DELETE of whole objects in one bucket, over libcurl with AWS Signature V4
// (CURLOPT_AWS_SIGV4). Works with AWS S3 and S3-compatible servers (MinIO, Ceph RGW, Swift's
// s3api; the tests run Swift).
//
//  - List pages through the keys under a prefix (ListObjects, 1,000 a page), with each
//    object's size and Last-Modified time; Head gives the same for one key.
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
#include <vector>

#include "hdmap/core/status.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::storage::s3 {

using storage::S3Config;

struct ObjectInfo {
  std::string key;
  uint64_t size = 0;
  int64_t last_modified_ns = 0;  ///< the server's Last-Modified (second resolution)
};

struct ListPage {
  std::vector<ObjectInfo> objects;  ///< in key order
  bool truncated = false;           ///< more keys follow: List again after the last one
};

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
  /// The object's size and time, or nullopt when it does not exist.
  Result<std::optional<ObjectInfo>> Head(const std::string& key) const;
  /// Keys under `prefix` after `after` ("" from the start). Errors as above; INTERNAL for a
  /// listing that does not parse.
  Result<ListPage> List(const std::string& prefix, const std::string& after) const;
  Status Delete(const std::string& key) const;

  const S3Config& options() const { return o_; }

 private:
  explicit Client(S3Config o) : o_(std::move(o)) {}
  struct Response {
    long http = 0;
    std::string body;
    uint64_t content_length = 0;
    int64_t last_modified_ns = 0;
  };
  // One request with retries. `key` empty: the bucket itself; `query` (encoded) follows a '?'.
  Result<Response> Request(const char* method, const std::string& key, std::string_view body,
                           const std::string& payload_sha256, uint64_t max_bytes, const std::string& query = "") const;
  std::string Url(const std::string& key) const;
  Status ToStatus(const Response& r, const char* method, const std::string& key) const;
  S3Config o_;
};

}  // namespace hdmap::storage::s3
