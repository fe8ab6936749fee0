/// @file cloud_io.hpp
/// @brief Reading point clouds from files for the CLI, the importers, the benchmarks and the
/// tests: PCD and PLY through PCL io (x y z and, where present, intensity, per-point time and
/// ring), and raw float32 `.bin` scans (KITTI `x y z i`, or `x y z`).
/// PCL stays here (tools/), never in core. Errors are Status values, never exceptions.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::tools {

enum class BinFields { kAuto, kXyzi, kXyz };

struct CloudReadOptions {
  /// `.bin` record layout. kAuto: 16-byte x y z i unless the size only fits 12-byte x y z.
  BinFields bin_fields = BinFields::kAuto;
};

/// A cloud as read; the per-point fields are empty when the file has none, else one per point.
struct Cloud {
  core::Points points;
  std::vector<float> intensity;  ///< `intensity` (PCD/PLY; also `i`), or a 16-byte .bin's 4th value
  /// Per-point time in seconds, in the file's own origin (relative or absolute): PCD/PLY fields
  /// `time`, `t` or `timestamp` (the first present). Floating-point fields are seconds (Velodyne
  /// drivers' `time`, Hesai's `timestamp`) unless their span over the cloud exceeds 10, when they
  /// are nanoseconds (Livox's `timestamp`); integer fields are nanoseconds (Ouster's `t`).
  std::vector<double> time_s;
  std::vector<uint16_t> ring;  ///< `ring` (Velodyne, Ouster, Hesai drivers) or `laser_id`
  std::string note;            ///< what was assumed, e.g. the .bin layout or the time field's unit
};

/// Reads `.pcd`, `.ply` or `.bin` (by extension). Errors: NOT_FOUND, INVALID_ARGUMENT (unknown
/// extension, size not a multiple of the record), DATA_LOSS (unparsable file, a field that does not
/// fit its point record, a ring outside 0..65535).
Result<Cloud> ReadCloud(const std::string& path, const CloudReadOptions& options = {});

/// Writes points as a binary PCD (x y z float32). Errors: UNAVAILABLE on I/O failure.
Status WritePcd(const std::string& path, const core::Points& points);

/// Reads a 4x4 row-major matrix (16 numbers; '#' lines are comments). Errors as above.
Result<core::Pose> ReadMatrixFile(const std::string& path);

}  // namespace hdmap::tools
