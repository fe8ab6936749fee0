/// @file tile_codec.hpp
/// @brief Tile ⇄ bytes, in two profiles (format v2, reads v1; docs/tile-format.md).
///
///  - `kExact`: the copy of record the store keeps and merges. Lossless: voxel keys, counts,
///    sums and sums of outer products (double), evidence counts and times, provenance come back
///    bit for bit, so merges and subtracting a drive stay exact. Plain packed little-endian.
///  - `kCompact`: what clients fetch. NDT layers only (no evidence), quantized, Draco-encoded per
///    layer as integers we quantize ourselves. The finest layer (and any layer with no finer one
///    dividing it) is *plain*: the mean's offset from the voxel centre in steps of
///    `position_step_m`, the covariance as log-eigenvalues (the smallest more coarsely: it hardly
///    moves the covariance) plus an eigenvector rotation (a quaternion with w ≥ 1/2: positive
///    definite whatever the quantization), and the point count in quarter-octaves (round(4·log2
///    n): a weight, not the exact n). A coarser layer whose resolution is an integer multiple of
///    a finer one's (2 m over 1 m) is *predicted*: each coarse cell is sent as residuals against
///    the sum of its fine cells as the decoder rebuilds them (mean offset, the matrix log of the
///    covariance whitened by the prediction, count code): nearly free where the fine cells hold
///    all of its points. Keys travel beside the Draco stream: linear varint deltas (deflated), or
///    for a layer under one twice as coarse, one child mask byte per coarse cell (deflated), so
///    decoding knows exactly which cell is which. Cells with fewer than `min_count` points are
///    left out.
///
/// Both start with a small versioned header (magic "HDMT", format version, profile, map id, tile
/// key, tile size, layer resolutions and cell counts, payload size, and an XXH3-64 hash over
/// the payload and every other header byte).
/// The tile's version number lives in the store's metadata, not in these bytes.
///
/// Deterministic: the same tile content always encodes to the same bytes in each profile (cells
/// are sorted by key first), so `ContentHash` can serve as an ETag.
///
/// Untrusted input: DecodeTile validates every header field and size, checks the payload hash
/// before Draco sees a byte, bounds allocations by `DecodeOptions`, and checks decoded counts
/// against the header. What is and is not defended: docs/formats.md. Thread-safe (no state).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::codec {

enum class Profile : uint8_t { kExact = 1, kCompact = 2 };
const char* ProfileName(Profile p);

/// Written: 2 (compact layers may be predicted from a finer layer). Read: 1 and 2.
inline constexpr uint16_t kFormatVersion = 2;
inline constexpr uint16_t kMinFormatVersion = 1;

/// Defaults chosen by `hdmap-bench codec` on the KITTI 07 map and a 1 km simulated map
/// (docs/benchmarks.md): within the accuracy goals (mean position error < 2 mm, covariance
/// Frobenius error < 1%, registration difference < 5 mm / 0.02°) with margin.
struct CompactConfig {
  double position_step_m = 0.003;   ///< quantization step of the mean (m; every layer; ≤ the resolution)
  int log_eigen_bits = 9;           ///< log of the two largest covariance eigenvalues
  int log_eigen_minor_bits = 6;     ///< log of the smallest (thin-direction) eigenvalue
  int rotation_bits = 8;            ///< quaternion x y z of the eigenvector frame
  uint32_t min_count = 6;           ///< cells with fewer points are not sent (NDT's minimum)
  double eigen_floor_ratio = 1e-4;  ///< eigenvalues clamped to ≥ ratio × largest before the log
  int draco_speed = 5;              ///< Draco encoding/decoding speed 0 (best compression) .. 10
  /// A layer whose resolution is an integer multiple of a finer layer's (2 m over 1 m) is sent as
  /// residuals against the sum of its fine cells (format v2); false sends every layer on its own.
  bool predict_coarse_layers = true;
  /// Step of a predicted cell's covariance residual (matrix log of the covariance whitened by the
  /// prediction; dimensionless: ~ the relative error it allows).
  double coarse_cov_step = 0.02;
};

struct EncodeOptions {
  Profile profile = Profile::kExact;
  std::string map_id;  ///< ≤ 255 bytes
  CompactConfig compact;
};

struct DecodeOptions {
  bool verify_hash = true;                  ///< false only in the fuzzer and tests
  uint64_t max_bytes = 256ull << 20;        ///< reject larger blobs
  uint32_t max_cells_per_layer = 1u << 24;  ///< reject headers claiming more
  uint32_t max_provenance = 1u << 16;
};

struct LayerInfo {
  double resolution_m = 0.0;
  uint32_t cells = 0;
  uint32_t bytes = 0;
};

struct TileHeader {
  uint16_t format_version = kFormatVersion;
  Profile profile = Profile::kExact;
  std::string map_id;
  core::TileKey key;
  double tile_size = 0.0;
  std::vector<LayerInfo> layers;
  LayerInfo evidence;  ///< resolution, count and bytes of the evidence block
  uint32_t provenance_count = 0;
  uint32_t provenance_bytes = 0;
  uint64_t payload_size = 0;
  uint64_t payload_hash = 0;  ///< XXH3-64 of the blob without this field (payload + header)
  uint32_t header_size = 0;
};

struct DecodedTile {
  TileHeader header;
  core::Tile tile;  ///< compact: statistics rebuilt from mean, covariance and count (lossy)
};

/// Errors: INVALID_ARGUMENT (map id too long, bad compact config, invalid tile config).
Result<std::string> EncodeTile(const core::Tile& tile, const EncodeOptions& options = {});
/// Parses and validates the header only. Errors: DATA_LOSS (corrupt/truncated), INVALID_ARGUMENT
/// (unsupported version or profile, limits exceeded).
Result<TileHeader> ReadHeader(std::string_view bytes, const DecodeOptions& options = {});
/// Full decode. Errors as ReadHeader, plus DATA_LOSS for a hash mismatch or bad payload.
Result<DecodedTile> DecodeTile(std::string_view bytes, const DecodeOptions& options = {});
/// XXH3-64 of the whole blob, hex: the tile's ETag.
std::string ContentHash(std::string_view bytes);

}  // namespace hdmap::codec
