// Drive-log framing: little-endian fields and zlib crc32 (docs/formats.md, "Drive logs").
#include "hdmap/logformat/log_format.hpp"

#include <zlib.h>

#include <cstring>
#include <string>

namespace hdmap::storage {

uint32_t Crc32(const void* data, size_t n, uint32_t crc) {
  // crc32_z takes a size_t length, so chunks above 4 GiB would need no loop either.
  return static_cast<uint32_t>(crc32_z(crc, static_cast<const Bytef*>(data), n));
}

void PutU32(uint32_t v, unsigned char* p) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<unsigned char>(v >> (8 * i));
}

void PutU64(uint64_t v, unsigned char* p) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<unsigned char>(v >> (8 * i));
}

uint32_t GetU32(const unsigned char* p) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

uint64_t GetU64(const unsigned char* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

std::array<unsigned char, kFileHeaderBytes> EncodeFileHeader() {
  std::array<unsigned char, kFileHeaderBytes> h{};
  std::memcpy(h.data(), kLogMagic.data(), kLogMagic.size());
  PutU32(kLogFormatVersion, h.data() + 8);
  PutU32(Crc32(h.data(), 12), h.data() + 12);
  return h;
}

Status DecodeFileHeader(const unsigned char* bytes) {
  if (std::memcmp(bytes, kLogMagic.data(), kLogMagic.size()) != 0) {
    return Status::InvalidArgument("bad magic (not an hdmap drive log)");
  }
  if (Crc32(bytes, 12) != GetU32(bytes + 12)) return Status::DataLoss("crc mismatch (file header)");
  const uint32_t version = GetU32(bytes + 8);
  if (version != kLogFormatVersion) {
    return Status::Unimplemented("unsupported log format version " + std::to_string(version) +
                                 " (this reader supports " + std::to_string(kLogFormatVersion) + ")");
  }
  return Status::Ok();
}

std::array<unsigned char, kChunkHeaderBytes> EncodeChunkHeader(uint32_t payload_bytes, uint32_t type,
                                                               uint32_t payload_crc) {
  std::array<unsigned char, kChunkHeaderBytes> h{};
  PutU32(payload_bytes, h.data());
  PutU32(type, h.data() + 4);
  PutU32(payload_crc, h.data() + 8);
  PutU32(Crc32(h.data(), 12), h.data() + 12);
  return h;
}

Result<ChunkHeader> DecodeChunkHeader(const unsigned char* bytes) {
  // The header has its own CRC so a corrupt length is reported as corruption, not as a
  // truncation or a huge allocation.
  if (Crc32(bytes, 12) != GetU32(bytes + 12)) return Status::DataLoss("crc mismatch (chunk header)");
  ChunkHeader h;
  h.payload_bytes = GetU32(bytes);
  h.type = GetU32(bytes + 4);
  h.payload_crc = GetU32(bytes + 8);
  return h;
}

Result<size_t> ScanChunks(std::string_view bytes, uint64_t* offset, uint64_t max_chunk_bytes,
                          const std::function<Status(const ChunkView&)>& on_chunk, std::string_view limit_name) {
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const size_t n = bytes.size();
  size_t pos = 0;
  if (*offset == 0) {
    if (n < kFileHeaderBytes) return size_t{0};
    const Status s = DecodeFileHeader(p);
    if (!s.ok()) return Status(s.code(), "file header: " + s.message());
    pos = kFileHeaderBytes;
    *offset = kFileHeaderBytes;
  }
  while (n - pos >= kChunkHeaderBytes) {
    const std::string where = "chunk at offset " + std::to_string(*offset) + ": ";
    auto h = DecodeChunkHeader(p + pos);
    if (!h.ok()) return Status(h.status().code(), where + h.status().message());
    if (h->payload_bytes > max_chunk_bytes) {
      return Status::InvalidArgument(where + "oversized (payload length " + std::to_string(h->payload_bytes) +
                                     " above " + std::string(limit_name) + " " + std::to_string(max_chunk_bytes) + ")");
    }
    const size_t total = kChunkHeaderBytes + h->payload_bytes;
    if (n - pos < total) break;
    const unsigned char* payload = p + pos + kChunkHeaderBytes;
    if (Crc32(payload, h->payload_bytes) != h->payload_crc) return Status::DataLoss(where + "crc mismatch (payload)");
    ChunkView chunk;
    chunk.offset = *offset;
    chunk.type = h->type;
    chunk.payload = std::string_view(reinterpret_cast<const char*>(payload), h->payload_bytes);
    const Status s = on_chunk(chunk);
    if (!s.ok()) return Status(s.code(), where + s.message());
    pos += total;
    *offset += total;
  }
  return pos;
}

}  // namespace hdmap::storage
