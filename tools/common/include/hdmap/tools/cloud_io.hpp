/// @file cloud_io.hpp
/// @brief Reading point clouds from files for the CLI, the benchmarks and the tests:
/// PCD and PLY through PCL io, and raw float32 `.bin` scans (KITTI `x y z i`, or `x y z`).
/// PCL stays here (tools/), never in core. Errors are Status values, never exceptions.
#pragma once

#include <string>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::tools {

enum class BinFields { kAuto, kXyzi, kXyz };

struct CloudReadOptions {
  /// `.bin` record layout. kAuto: 16-byte x y z i unless the size only fits 12-byte x y z.
  BinFields bin_fields = BinFields::kAuto;
};

struct Cloud {
  core::Points points;
  std::string note;  ///< e.g. which .bin layout was assumed when the size fits both
};

/// Reads `.pcd`, `.ply` or `.bin` (by extension). Errors: NOT_FOUND, INVALID_ARGUMENT (unknown
/// extension, size not a multiple of the record), DATA_LOSS (unparsable file).
Result<Cloud> ReadCloud(const std::string& path, const CloudReadOptions& options = {});

/// Writes points as a binary PCD (x y z float32). Errors: UNAVAILABLE on I/O failure.
Status WritePcd(const std::string& path, const core::Points& points);

/// Reads a 4x4 row-major matrix (16 numbers; '#' lines are comments). Errors as above.
Result<core::Pose> ReadMatrixFile(const std::string& path);

}  // namespace hdmap::tools
