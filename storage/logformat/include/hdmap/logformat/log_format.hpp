/// @file log_format.hpp
/// @brief The drive-log file layout (docs/formats.md, "Drive logs"): constants and the encoding of
/// the fixed-size file header and chunk headers, shared by LogWriter, LogReader and anything that
/// inspects or streams log bytes (an upload handler that checks chunks as they arrive).
///
/// Layout, all integers little-endian, CRC = zlib crc32 (IEEE 802.3, the one `zlib.crc32` computes):
/// @code
///   file header (16 bytes): "HDMAPLOG" | u32 format_version (1) | u32 crc32(bytes 0..11)
///   chunk (16 + N bytes):   u32 payload_length N | u32 type | u32 crc32(payload) | u32 crc32(bytes 0..11) | payload
///   chunk 0: type 1, a serialized hdmap.v1.DriveLogHeader
///   chunks 1..: type 2, one serialized hdmap.v1.DriveLogFrame each
///   last chunk: type 3 (end of log), payload u64 frame count; nothing may follow it
/// @endcode
/// Chunk types with bit 31 set are optional: a reader that does not know one verifies and skips it.
/// A missing end chunk means the log is truncated, so every strict prefix of a log is detected.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <string_view>

#include "hdmap/core/status.hpp"

namespace hdmap::storage {

/// The 8 magic bytes that open every drive log.
inline constexpr std::string_view kLogMagic = "HDMAPLOG";
/// Version of the file layout above (not of the messages: DriveLogHeader.format_version is that).
inline constexpr uint32_t kLogFormatVersion = 1;
inline constexpr size_t kFileHeaderBytes = 16;
inline constexpr size_t kChunkHeaderBytes = 16;
/// Default bound on one chunk's payload (LogReaderConfig / LogWriterConfig::max_chunk_bytes).
inline constexpr uint64_t kDefaultMaxChunkBytes = 64ull << 20;
/// Hard upper bound on max_chunk_bytes: protobuf parses at most 2 GiB - 1 bytes at once.
inline constexpr uint64_t kMaxChunkBytesLimit = (1ull << 31) - 1;
/// Payload size of the end-of-log chunk (u64 frame count).
inline constexpr uint32_t kEndChunkPayloadBytes = 8;

/// Chunk types. Unknown types with kOptionalChunkBit set are skipped by readers; other unknown
/// types are an error (a newer writer requires a newer reader).
enum class ChunkType : uint32_t {
  kHeader = 1,  ///< payload: hdmap.v1.DriveLogHeader
  kFrame = 2,   ///< payload: hdmap.v1.DriveLogFrame
  kEnd = 3,     ///< payload: u64 number of kFrame chunks in the log
};
inline constexpr uint32_t kOptionalChunkBit = 0x80000000u;

/// A decoded chunk header (its 16 bytes without the header CRC, which DecodeChunkHeader checks).
struct ChunkHeader {
  uint32_t payload_bytes = 0;
  uint32_t type = 0;
  uint32_t payload_crc = 0;
};

/// zlib crc32 of `n` bytes, continuing from `crc` (0 to start).
uint32_t Crc32(const void* data, size_t n, uint32_t crc = 0);

/// Little-endian integer encoding at `p` (any alignment).
void PutU32(uint32_t v, unsigned char* p);
void PutU64(uint64_t v, unsigned char* p);
uint32_t GetU32(const unsigned char* p);
uint64_t GetU64(const unsigned char* p);

/// The 16-byte file header for kLogFormatVersion.
std::array<unsigned char, kFileHeaderBytes> EncodeFileHeader();

/// Checks a file header. INVALID_ARGUMENT if the magic is wrong (not a drive log), DATA_LOSS if
/// the header CRC does not match, UNIMPLEMENTED for a format version this reader does not know.
/// Messages do not carry a location prefix; the caller adds it.
Status DecodeFileHeader(const unsigned char* bytes);

/// The 16-byte header of a chunk with the given payload length, type and payload CRC.
std::array<unsigned char, kChunkHeaderBytes> EncodeChunkHeader(uint32_t payload_bytes, uint32_t type,
                                                               uint32_t payload_crc);

/// Decodes a chunk header; DATA_LOSS "crc mismatch (chunk header)" if its CRC does not match.
Result<ChunkHeader> DecodeChunkHeader(const unsigned char* bytes);

/// A complete chunk whose header and payload CRCs matched.
struct ChunkView {
  uint64_t offset = 0;  ///< byte offset of its 16-byte header from the start of the log
  uint32_t type = 0;
  std::string_view payload;  ///< points into the bytes given to ScanChunks
};

/// The framing of log bytes held in memory, for readers that receive a log in pieces (an upload
/// handler, a client reading a file's first chunk). `bytes` are the log from byte `*offset` on;
/// offset 0 means they start with the file header, which is checked first. Calls `on_chunk` for
/// each complete chunk in order and advances `*offset` past it; stops at a chunk not yet complete
/// (the caller keeps those bytes and calls again with more). Returns the bytes consumed.
/// Errors, with "chunk at offset X: " or "file header: " before the message: DecodeFileHeader's,
/// DATA_LOSS "crc mismatch (chunk header|payload)", INVALID_ARGUMENT "oversized" (a length above
/// `max_chunk_bytes`, named `limit_name` in the message), and whatever `on_chunk` returns (given the same prefix). On
/// error `*offset` is the offset of the failing chunk. Chunk order and contents are not checked here
/// (DriveLogValidator, LogReader do that).
Result<size_t> ScanChunks(std::string_view bytes, uint64_t* offset, uint64_t max_chunk_bytes,
                          const std::function<Status(const ChunkView&)>& on_chunk,
                          std::string_view limit_name = "max_chunk_bytes");

}  // namespace hdmap::storage
