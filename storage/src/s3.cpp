#include "s3.hpp"

#include <curl/curl.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

namespace hdmap::storage::s3 {
namespace {

// SHA-256 of the empty string: the payload hash of GET, HEAD and DELETE.
constexpr const char* kEmptySha256 = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855";

void GlobalInit() {
  static std::once_flag once;
  std::call_once(once, [] { curl_global_init(CURL_GLOBAL_DEFAULT); });
}

bool KeyChar(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '/' || c == '.' ||
         c == '_' || c == '-';
}

// The <Code> of an S3 error document, or "".
std::string ErrorCode(const std::string& body) {
  const size_t b = body.find("<Code>");
  const size_t e = body.find("</Code>");
  if (b == std::string::npos || e == std::string::npos || e < b) return {};
  return body.substr(b + 6, e - b - 6);
}

// RFC 3986 unreserved characters stay, everything else is %XX (SigV4's query encoding).
std::string QueryEncode(const std::string& v) {
  static const char* hex = "0123456789ABCDEF";
  std::string out;
  for (unsigned char c : v) {
    if (std::isalnum(c) || c == '-' || c == '.' || c == '_' || c == '~') {
      out.push_back(static_cast<char>(c));
    } else {
      out += {'%', hex[c >> 4], hex[c & 15]};
    }
  }
  return out;
}

// The text of every <tag>...</tag> inside `xml` from `from`, in order.
std::vector<std::string> Elements(const std::string& xml, const std::string& tag) {
  std::vector<std::string> out;
  const std::string open = "<" + tag + ">", close = "</" + tag + ">";
  size_t pos = 0;
  while (true) {
    const size_t b = xml.find(open, pos);
    if (b == std::string::npos) break;
    const size_t e = xml.find(close, b + open.size());
    if (e == std::string::npos) break;
    out.push_back(xml.substr(b + open.size(), e - b - open.size()));
    pos = e + close.size();
  }
  return out;
}

// "2026-12-25T09:00:00.000Z" (ISO 8601, UTC) to ns since the epoch; -1 when malformed.
int64_t ParseIsoTime(const std::string& t) {
  std::tm tm{};
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, s = 0;
  if (std::sscanf(t.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d", &y, &mo, &d, &h, &mi, &s) != 6) return -1;
  tm.tm_year = y - 1900, tm.tm_mon = mo - 1, tm.tm_mday = d, tm.tm_hour = h, tm.tm_min = mi, tm.tm_sec = s;
  const time_t secs = ::timegm(&tm);
  return secs < 0 ? -1 : static_cast<int64_t>(secs) * 1'000'000'000;
}

struct Sink {
  CURL* handle;
  std::string* out;
  uint64_t max_bytes;
  bool too_large = false;
};

size_t WriteBody(char* data, size_t size, size_t n, void* user) {
  auto* s = static_cast<Sink*>(user);
  const size_t bytes = size * n;
  long http = 0;
  curl_easy_getinfo(s->handle, CURLINFO_RESPONSE_CODE, &http);
  const uint64_t limit = http >= 300 ? std::max<uint64_t>(s->max_bytes, 64 << 10) : s->max_bytes;  // error XML
  if (s->out->size() + bytes > limit) {
    s->too_large = true;
    return 0;  // aborts the transfer
  }
  s->out->append(data, bytes);
  return bytes;
}

struct CurlDeleter {
  void operator()(CURL* c) const { curl_easy_cleanup(c); }
};
struct SlistDeleter {
  void operator()(curl_slist* l) const { curl_slist_free_all(l); }
};

}  // namespace

Result<Client> Client::Create(S3Config o) {
  if (o.endpoint.rfind("http://", 0) != 0 && o.endpoint.rfind("https://", 0) != 0) {
    return Status::InvalidArgument("s3.endpoint: must start with http:// or https:// (got '" + o.endpoint + "')");
  }
  while (!o.endpoint.empty() && o.endpoint.back() == '/') o.endpoint.pop_back();
  if (o.bucket.size() < 3 || o.bucket.size() > 63) return Status::InvalidArgument("s3.bucket: must be 3-63 characters");
  for (char c : o.bucket) {
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-' || c == '.')) {
      return Status::InvalidArgument("s3.bucket: '" + o.bucket + "' is not a valid bucket name ([a-z0-9.-])");
    }
  }
  if (o.region.empty()) return Status::InvalidArgument("s3.region: empty");
  if (o.access_key.empty() || o.secret_key.empty()) {
    return Status::InvalidArgument("s3: access key and secret key are required");
  }
  if (o.timeout_ms < 100) return Status::InvalidArgument("s3.timeout_ms: must be >= 100");
  if (o.attempts < 1) return Status::InvalidArgument("s3.attempts: must be >= 1");
  GlobalInit();
  return Client(std::move(o));
}

std::string Client::Url(const std::string& key) const {
  if (o_.path_style) return o_.endpoint + "/" + o_.bucket + (key.empty() ? "" : "/" + key);
  const size_t scheme = o_.endpoint.find("://") + 3;
  return o_.endpoint.substr(0, scheme) + o_.bucket + "." + o_.endpoint.substr(scheme) + "/" + key;
}

Result<Client::Response> Client::Request(const char* method, const std::string& key, std::string_view body,
                                         const std::string& payload_sha256, uint64_t max_bytes,
                                         const std::string& query) const {
  for (char c : key) {
    if (!KeyChar(c)) return Status::InvalidArgument("s3: key '" + key + "' has a character outside [A-Za-z0-9/._-]");
  }
  const std::string url = Url(key) + (query.empty() ? "" : "?" + query);
  const std::string what = std::string("s3: ") + method + " " + o_.bucket + "/" + key;
  Status last;
  for (int attempt = 1; attempt <= o_.attempts; ++attempt) {
    if (attempt > 1) std::this_thread::sleep_for(std::chrono::milliseconds(100LL << std::min(attempt - 2, 5)));
    std::unique_ptr<CURL, CurlDeleter> h(curl_easy_init());
    if (!h) return Status::ResourceExhausted(what + ": cannot allocate a curl handle");
    CURL* c = h.get();
    Response r;
    Sink sink{c, &r.body, max_bytes};
    std::unique_ptr<curl_slist, SlistDeleter> headers;
    auto add = [&](const std::string& hdr) { headers.reset(curl_slist_append(headers.release(), hdr.c_str())); };
    add("x-amz-content-sha256: " + payload_sha256);
    const std::string sigv4 = "aws:amz:" + o_.region + ":s3";
    curl_easy_setopt(c, CURLOPT_URL, url.c_str());
    curl_easy_setopt(c, CURLOPT_AWS_SIGV4, sigv4.c_str());
    curl_easy_setopt(c, CURLOPT_USERNAME, o_.access_key.c_str());
    curl_easy_setopt(c, CURLOPT_PASSWORD, o_.secret_key.c_str());
    curl_easy_setopt(c, CURLOPT_TIMEOUT_MS, static_cast<long>(o_.timeout_ms));
    curl_easy_setopt(c, CURLOPT_CONNECTTIMEOUT_MS, static_cast<long>(std::min<int64_t>(o_.timeout_ms, 10000)));
    curl_easy_setopt(c, CURLOPT_NOSIGNAL, 1L);
    curl_easy_setopt(c, CURLOPT_FILETIME, 1L);
    curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, WriteBody);
    curl_easy_setopt(c, CURLOPT_WRITEDATA, &sink);
    const std::string m = method;
    if (m == "HEAD") {
      curl_easy_setopt(c, CURLOPT_NOBODY, 1L);
    } else if (m == "PUT") {
      add("Content-Type: application/octet-stream");
      curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, "PUT");
      curl_easy_setopt(c, CURLOPT_POSTFIELDS, body.data());
      curl_easy_setopt(c, CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(body.size()));
    } else if (m != "GET") {
      curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, method);
    }
    curl_easy_setopt(c, CURLOPT_HTTPHEADER, headers.get());
    const CURLcode rc = curl_easy_perform(c);
    if (rc == CURLE_WRITE_ERROR && sink.too_large) {
      return Status::ResourceExhausted(what + ": object larger than " + std::to_string(max_bytes) + " bytes");
    }
    if (rc != CURLE_OK) {
      last = Status::Unavailable(what + ": " + curl_easy_strerror(rc));
      continue;
    }
    curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &r.http);
    curl_off_t len = -1;
    curl_easy_getinfo(c, CURLINFO_CONTENT_LENGTH_DOWNLOAD_T, &len);
    r.content_length = len > 0 ? static_cast<uint64_t>(len) : 0;
    curl_off_t filetime = -1;
    curl_easy_getinfo(c, CURLINFO_FILETIME_T, &filetime);
    r.last_modified_ns = filetime > 0 ? static_cast<int64_t>(filetime) * 1'000'000'000 : 0;
    if (r.http >= 500 || r.http == 429) {
      last = ToStatus(r, method, key);
      continue;
    }
    return r;
  }
  return last;
}

Status Client::ToStatus(const Response& r, const char* method, const std::string& key) const {
  if (r.http >= 200 && r.http < 300) return Status::Ok();
  const std::string code = ErrorCode(r.body);
  std::string msg = std::string("s3: ") + method + " " + o_.bucket + "/" + key + ": HTTP " + std::to_string(r.http) +
                    (code.empty() ? "" : " " + code);
  if (r.http == 404) return Status::NotFound(std::move(msg));
  if (r.http == 401 || r.http == 403) return {StatusCode::kPermissionDenied, std::move(msg)};
  if (r.http == 507 || code == "EntityTooLarge") return Status::ResourceExhausted(std::move(msg));
  if (r.http >= 500 || r.http == 429) return Status::Unavailable(std::move(msg));
  return Status::Internal(std::move(msg));
}

Status Client::CheckBucket() const {
  HDMAP_ASSIGN_OR_RETURN(Response r, Request("HEAD", "", {}, kEmptySha256, 1 << 20));
  return ToStatus(r, "HEAD", "");
}

Status Client::CreateBucket() const {
  HDMAP_ASSIGN_OR_RETURN(Response r, Request("PUT", "", {}, kEmptySha256, 1 << 20));
  if (r.http == 409 && ErrorCode(r.body) == "BucketAlreadyOwnedByYou") return Status::Ok();
  return ToStatus(r, "PUT", "");
}

Status Client::Put(const std::string& key, std::string_view bytes, const std::string& sha256_hex) const {
  HDMAP_ASSIGN_OR_RETURN(Response r, Request("PUT", key, bytes, sha256_hex, 1 << 20));
  return ToStatus(r, "PUT", key);
}

Result<std::string> Client::Get(const std::string& key, uint64_t max_bytes) const {
  HDMAP_ASSIGN_OR_RETURN(Response r, Request("GET", key, {}, kEmptySha256, max_bytes));
  HDMAP_RETURN_IF_ERROR(ToStatus(r, "GET", key));
  return std::move(r.body);
}

Result<std::optional<ObjectInfo>> Client::Head(const std::string& key) const {
  HDMAP_ASSIGN_OR_RETURN(Response r, Request("HEAD", key, {}, kEmptySha256, 1 << 20));
  if (r.http == 404) return std::optional<ObjectInfo>();
  HDMAP_RETURN_IF_ERROR(ToStatus(r, "HEAD", key));
  return std::optional<ObjectInfo>(ObjectInfo{key, r.content_length, r.last_modified_ns});
}

Result<ListPage> Client::List(const std::string& prefix, const std::string& after) const {
  for (const std::string* v : {&prefix, &after}) {
    for (char c : *v) {
      if (!KeyChar(c)) return Status::InvalidArgument("s3: list: '" + *v + "' has a character outside [A-Za-z0-9/._-]");
    }
  }
  // Query parameters in sorted order (SigV4's canonical query string).
  std::string query = after.empty() ? "" : "marker=" + QueryEncode(after) + "&";
  query += "max-keys=1000&prefix=" + QueryEncode(prefix);
  HDMAP_ASSIGN_OR_RETURN(Response r, Request("GET", "", {}, kEmptySha256, 16u << 20, query));
  HDMAP_RETURN_IF_ERROR(ToStatus(r, "GET", "?" + query));
  ListPage page;
  const std::vector<std::string> truncated = Elements(r.body, "IsTruncated");
  if (truncated.empty())
    return Status::Internal("s3: list " + o_.bucket + "/" + prefix + ": no IsTruncated in the reply");
  page.truncated = truncated.front() == "true";
  for (const std::string& item : Elements(r.body, "Contents")) {
    const auto key = Elements(item, "Key"), size = Elements(item, "Size"), time = Elements(item, "LastModified");
    if (key.size() != 1 || size.size() != 1 || time.size() != 1) {
      return Status::Internal("s3: list " + o_.bucket + "/" + prefix +
                              ": a Contents entry without Key, Size or "
                              "LastModified");
    }
    ObjectInfo info;
    info.key = key.front();
    char* end = nullptr;
    info.size = std::strtoull(size.front().c_str(), &end, 10);
    info.last_modified_ns = ParseIsoTime(time.front());
    if (end == size.front().c_str() || *end != '\0' || info.last_modified_ns < 0) {
      return Status::Internal("s3: list " + o_.bucket + "/" + prefix + ": malformed entry for '" + info.key + "'");
    }
    page.objects.push_back(std::move(info));
  }
  if (page.truncated && page.objects.empty()) {
    return Status::Internal("s3: list " + o_.bucket + "/" + prefix + ": truncated reply without keys");
  }
  return page;
}

Status Client::Delete(const std::string& key) const {
  HDMAP_ASSIGN_OR_RETURN(Response r, Request("DELETE", key, {}, kEmptySha256, 1 << 20));
  if (r.http == 404) return Status::Ok();
  return ToStatus(r, "DELETE", key);
}

}  // namespace hdmap::storage::s3
