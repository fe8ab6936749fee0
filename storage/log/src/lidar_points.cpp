// LidarPoints <-> LidarScan: float32 little-endian records (lidar_points.hpp).
#include "hdmap/storage/log/lidar_points.hpp"

#include <bit>
#include <cstring>
#include <limits>
#include <string>

namespace hdmap::storage {

// The payload is little-endian float32; on a little-endian host a record is the in-memory float
// layout, so packing is a copy. A big-endian port would byte-swap here.
static_assert(std::endian::native == std::endian::little, "drive-log point packing assumes a little-endian host");
static_assert(sizeof(float) == 4 && std::numeric_limits<float>::is_iec559, "float must be IEEE-754 binary32");

Status PackLidarScan(const LidarScan& scan, hdmap::v1::LidarPoints* out) {
  const size_t n = scan.xyz.size();
  auto check = [n](size_t got, const char* what) {
    return got == 0 || got == n ? Status::Ok()
                                : Status::InvalidArgument(std::string("LidarScan.") + what + " has " +
                                                          std::to_string(got) + " entries for " + std::to_string(n) +
                                                          " points (must be empty or one per point)");
  };
  HDMAP_RETURN_IF_ERROR(check(scan.intensity.size(), "intensity"));
  HDMAP_RETURN_IF_ERROR(check(scan.time_offset.size(), "time_offset"));
  HDMAP_RETURN_IF_ERROR(check(scan.label.size(), "label"));
  HDMAP_RETURN_IF_ERROR(check(scan.ring.size(), "ring"));
  std::string* xyzi = out->mutable_xyzi();
  xyzi->resize(n * kBytesPerPoint);
  char* p = xyzi->data();
  for (size_t i = 0; i < n; ++i, p += kBytesPerPoint) {
    const float rec[4] = {scan.xyz[i].x(), scan.xyz[i].y(), scan.xyz[i].z(),
                          scan.intensity.empty() ? 0.0f : scan.intensity[i]};
    std::memcpy(p, rec, kBytesPerPoint);
  }
  if (scan.time_offset.empty()) {
    out->clear_time_offsets();
  } else {
    out->mutable_time_offsets()->assign(reinterpret_cast<const char*>(scan.time_offset.data()),
                                        n * kBytesPerTimeOffset);
  }
  if (scan.label.empty()) {
    out->clear_labels();
  } else {
    out->mutable_labels()->assign(reinterpret_cast<const char*>(scan.label.data()), n);
  }
  if (scan.ring.empty()) {
    out->clear_rings();
  } else {
    out->mutable_rings()->assign(reinterpret_cast<const char*>(scan.ring.data()), n * kBytesPerRing);
  }
  return Status::Ok();
}

Result<size_t> LidarPointCount(const hdmap::v1::LidarPoints& points) {
  const size_t bytes = points.xyzi().size();
  if (bytes % kBytesPerPoint != 0) {
    return Status::DataLoss("LidarPoints.xyzi has " + std::to_string(bytes) + " bytes, not a multiple of " +
                            std::to_string(kBytesPerPoint) + " (float32 x y z intensity)");
  }
  const size_t n = bytes / kBytesPerPoint;
  if (!points.time_offsets().empty() && points.time_offsets().size() != n * kBytesPerTimeOffset) {
    return Status::DataLoss("LidarPoints.time_offsets has " + std::to_string(points.time_offsets().size()) +
                            " bytes for " + std::to_string(n) + " points (must be empty or 4 per point)");
  }
  if (!points.labels().empty() && points.labels().size() != n) {
    return Status::DataLoss("LidarPoints.labels has " + std::to_string(points.labels().size()) + " bytes for " +
                            std::to_string(n) + " points (must be empty or 1 per point)");
  }
  if (!points.rings().empty() && points.rings().size() != n * kBytesPerRing) {
    return Status::DataLoss("LidarPoints.rings has " + std::to_string(points.rings().size()) + " bytes for " +
                            std::to_string(n) + " points (must be empty or 2 per point)");
  }
  return n;
}

Status UnpackLidarScan(const hdmap::v1::LidarPoints& points, LidarScan* scan) {
  HDMAP_ASSIGN_OR_RETURN(const size_t n, LidarPointCount(points));
  scan->xyz.resize(n);
  scan->intensity.resize(n);
  const char* p = points.xyzi().data();
  for (size_t i = 0; i < n; ++i, p += kBytesPerPoint) {
    float rec[4];
    std::memcpy(rec, p, kBytesPerPoint);
    scan->xyz[i] = Eigen::Vector3f(rec[0], rec[1], rec[2]);
    scan->intensity[i] = rec[3];
  }
  scan->time_offset.resize(points.time_offsets().empty() ? 0 : n);
  if (!scan->time_offset.empty()) std::memcpy(scan->time_offset.data(), points.time_offsets().data(), n * 4);
  scan->label.assign(points.labels().begin(), points.labels().end());
  scan->ring.resize(points.rings().empty() ? 0 : n);
  if (!scan->ring.empty()) std::memcpy(scan->ring.data(), points.rings().data(), n * kBytesPerRing);
  return Status::Ok();
}

Result<LidarScan> UnpackLidarScan(const hdmap::v1::LidarPoints& points) {
  LidarScan scan;
  HDMAP_RETURN_IF_ERROR(UnpackLidarScan(points, &scan));
  return scan;
}

}  // namespace hdmap::storage
