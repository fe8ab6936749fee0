/// @file lidar_points.hpp
/// @brief Packing of LiDAR points to and from hdmap.v1.LidarPoints (docs/formats.md, "Drive logs").
///
/// Wire layout: `xyzi` holds float32 little-endian records x y z intensity, 16 bytes per point, in
/// the sensor frame (metres; intensity as the sensor reports it). Optional `time_offsets`: one
/// float32 per point, seconds after the frame timestamp (the first point's time), for deskewing.
/// Optional `labels`: one byte per point (0 unknown, 1 static, 2 dynamic in simulator truth).
/// Optional `rings`: one uint16 little-endian per point, the laser (beam index) that measured it.
/// Optional fields are empty or hold exactly one entry per point.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "hdmap/core/status.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::storage {

inline constexpr size_t kBytesPerPoint = 16;  ///< xyzi record
inline constexpr size_t kBytesPerTimeOffset = 4;
inline constexpr size_t kBytesPerRing = 2;

/// One LiDAR scan in the sensor frame.
struct LidarScan {
  std::vector<Eigen::Vector3f> xyz;  ///< metres, sensor frame
  std::vector<float> intensity;      ///< one per point (empty packs as 0)
  std::vector<float> time_offset;    ///< seconds after the frame timestamp; empty or one per point
  std::vector<uint8_t> label;        ///< empty or one per point
  std::vector<uint16_t> ring;        ///< laser (beam) index; empty or one per point
  size_t size() const { return xyz.size(); }
};

/// Packs `scan` into `*out` (replacing its contents). INVALID_ARGUMENT if intensity, time_offset,
/// label or ring is neither empty nor one per point.
Status PackLidarScan(const LidarScan& scan, hdmap::v1::LidarPoints* out);

/// Number of points of a packed payload; DATA_LOSS if xyzi is not a multiple of 16 bytes or an
/// optional field does not hold exactly one entry per point.
Result<size_t> LidarPointCount(const hdmap::v1::LidarPoints& points);

/// Unpacks into `*scan` (reusing its vectors' capacity). Errors as LidarPointCount; values are not
/// checked here (ValidateFrame does that).
Status UnpackLidarScan(const hdmap::v1::LidarPoints& points, LidarScan* scan);
Result<LidarScan> UnpackLidarScan(const hdmap::v1::LidarPoints& points);

}  // namespace hdmap::storage
