#include "log_repack.hpp"

#include <algorithm>

#include "hdmap/logformat/log_format.hpp"

namespace hdmap::fuzz {

std::string RepackLog(std::string_view in) {
  if (in.empty()) return {};
  if (static_cast<uint8_t>(in[0]) % 8 == 0) return std::string(in.substr(1));
  const auto fh = storage::EncodeFileHeader();
  std::string out(reinterpret_cast<const char*>(fh.data()), fh.size());
  size_t at = 1;
  while (at + 5 <= in.size()) {
    const uint8_t t = static_cast<uint8_t>(in[at]);
    const uint32_t type = t == 4 ? (storage::kOptionalChunkBit | 7u) : t;
    const uint32_t len = storage::GetU32(reinterpret_cast<const unsigned char*>(in.data() + at + 1));
    at += 5;
    const size_t n = std::min<size_t>(len, in.size() - at);
    const std::string_view payload = in.substr(at, n);
    at += n;
    const auto ch =
        storage::EncodeChunkHeader(static_cast<uint32_t>(n), type, storage::Crc32(payload.data(), payload.size()));
    out.append(reinterpret_cast<const char*>(ch.data()), ch.size());
    out.append(payload);
  }
  return out;
}

std::string RecordsOf(std::string_view log) {
  if (log.size() < storage::kFileHeaderBytes ||
      !storage::DecodeFileHeader(reinterpret_cast<const unsigned char*>(log.data())).ok()) {
    return {};
  }
  std::string out(1, '\x01');
  size_t at = storage::kFileHeaderBytes;
  while (at + storage::kChunkHeaderBytes <= log.size()) {
    auto h = storage::DecodeChunkHeader(reinterpret_cast<const unsigned char*>(log.data() + at));
    if (!h.ok() || at + storage::kChunkHeaderBytes + h->payload_bytes > log.size()) return {};
    out.push_back(static_cast<char>(h->type & storage::kOptionalChunkBit ? 4 : h->type));
    unsigned char len[4];
    storage::PutU32(h->payload_bytes, len);
    out.append(reinterpret_cast<const char*>(len), 4);
    out.append(log.substr(at + storage::kChunkHeaderBytes, h->payload_bytes));
    at += storage::kChunkHeaderBytes + h->payload_bytes;
  }
  return at == log.size() ? out : std::string();
}

}  // namespace hdmap::fuzz
