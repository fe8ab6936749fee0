#include "page_token.hpp"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/io/coded_stream.h>
#include <google/protobuf/io/zero_copy_stream_impl_lite.h>

#include <algorithm>
#include <charconv>
#include <memory>

#include "hdmap/digest/sha256.hpp"

namespace hdmap::server {
namespace {

constexpr std::string_view kPrefix = "p1.";
constexpr size_t kMaxTokenChars = 2048;

// The request's identity without its paging fields: the first 16 hex digits of the SHA-256 of
// its deterministic serialization.
std::string RequestHash(const google::protobuf::Message& request) {
  std::unique_ptr<google::protobuf::Message> m(request.New());
  m->CopyFrom(request);
  const auto* d = m->GetDescriptor();
  for (const char* name : {"page_token", "page_size", "limit"}) {
    if (const auto* f = d->FindFieldByName(name)) m->GetReflection()->ClearField(m.get(), f);
  }
  std::string bytes;
  {
    google::protobuf::io::StringOutputStream os(&bytes);
    google::protobuf::io::CodedOutputStream cos(&os);
    cos.SetSerializationDeterministic(true);
    m->SerializeToCodedStream(&cos);
  }
  return digest::Sha256Hex(bytes).substr(0, 16);
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

Status Bad(const std::string& why) { return Status::InvalidArgument("page_token: " + why); }

}  // namespace

std::string EncodePageToken(std::string_view rpc, const google::protobuf::Message& request,
                            const std::vector<std::string>& cursor) {
  std::string plain = std::string(rpc) + ";" + RequestHash(request);
  for (const auto& f : cursor) plain += ";" + f;
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out(kPrefix);
  for (unsigned char c : plain) {
    out.push_back(kHex[c >> 4]);
    out.push_back(kHex[c & 15]);
  }
  return out;
}

Result<std::vector<std::string>> DecodePageToken(std::string_view token, std::string_view rpc,
                                                 const google::protobuf::Message& request, size_t fields) {
  if (token.size() > kMaxTokenChars) return Bad("too long (not a token this server issued)");
  if (token.substr(0, kPrefix.size()) != kPrefix || (token.size() - kPrefix.size()) % 2 != 0) {
    return Bad("malformed (not a token this server issued)");
  }
  std::string plain;
  for (size_t i = kPrefix.size(); i < token.size(); i += 2) {
    const int hi = HexValue(token[i]), lo = HexValue(token[i + 1]);
    if (hi < 0 || lo < 0) return Bad("malformed (not a token this server issued)");
    plain.push_back(static_cast<char>(hi * 16 + lo));
  }
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {  // the last field takes the rest (an id may hold a ';')
    const size_t end = parts.size() + 1 < fields + 2 ? plain.find(';', start) : std::string::npos;
    parts.push_back(plain.substr(start, end == std::string::npos ? std::string::npos : end - start));
    if (end == std::string::npos) break;
    start = end + 1;
  }
  if (parts.size() != fields + 2) return Bad("malformed (not a token this server issued)");
  if (parts[0] != rpc) return Bad("issued by " + parts[0] + ", not " + std::string(rpc));
  if (parts[1] != RequestHash(request)) {
    return Bad("the request's filters differ from those of the call that returned the token");
  }
  return std::vector<std::string>(parts.begin() + 2, parts.end());
}

uint32_t PageSize(uint32_t page_size, uint32_t legacy_limit, uint32_t default_size, uint32_t max_size) {
  const uint32_t n = page_size != 0 ? page_size : legacy_limit != 0 ? legacy_limit : default_size;
  return std::max<uint32_t>(1, std::min(n, max_size));
}

Result<std::optional<std::pair<int64_t, std::string>>> DecodeTimeIdCursor(std::string_view token, std::string_view rpc,
                                                                          const google::protobuf::Message& request) {
  if (token.empty()) return std::optional<std::pair<int64_t, std::string>>();
  HDMAP_ASSIGN_OR_RETURN(auto cursor, DecodePageToken(token, rpc, request, 2));
  HDMAP_ASSIGN_OR_RETURN(int64_t t, ParseCursorInt(cursor[0]));
  return std::make_optional(std::make_pair(t, cursor[1]));
}

Result<int64_t> ParseCursorInt(const std::string& field) {
  int64_t v = 0;
  const auto r = std::from_chars(field.data(), field.data() + field.size(), v);
  if (r.ec != std::errc() || r.ptr != field.data() + field.size() || field.empty()) return Bad("malformed cursor");
  return v;
}

Result<uint64_t> ParseCursorUInt(const std::string& field) {
  uint64_t v = 0;
  const auto r = std::from_chars(field.data(), field.data() + field.size(), v);
  if (r.ec != std::errc() || r.ptr != field.data() + field.size() || field.empty()) return Bad("malformed cursor");
  return v;
}

}  // namespace hdmap::server
