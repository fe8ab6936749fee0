// LogEmitter: writes an importer's drive log, validating every message first (not installed).
#pragma once

#include <memory>
#include <string>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "hdmap/tools/import/importers.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::tools::internal {

/// Writes `T` into a Transform message (4x4 row-major).
void SetTransform(const core::Pose& T, hdmap::v1::Transform* out);

/// A header with one LiDAR sensor from `o` (log id defaulting to the file stem of `out_log`).
hdmap::v1::DriveLogHeader MakeImportHeader(const ImportLogOptions& o, const std::string& out_log,
                                           const std::string& default_model, uint32_t default_beams,
                                           const core::Pose& T_vehicle_sensor);

/// Packs a scan into `frame->points`, dropping the points whose x, y, z, intensity or time offset
/// is not finite (counted in *dropped) from every per-point field. Returns the number kept.
Result<size_t> PackScan(storage::LidarScan* scan, hdmap::v1::DriveLogFrame* frame, uint64_t* dropped);

class LogEmitter {
 public:
  /// Opens the writer; the header is validated and written at once.
  static Result<std::unique_ptr<LogEmitter>> Open(const std::string& out_log, const hdmap::v1::DriveLogHeader& header,
                                                  const ImportLogOptions& o);
  /// Sets frame->index, validates the frame (naming `what`, e.g. the scan file, on error), writes it.
  Status Emit(hdmap::v1::DriveLogFrame* frame, const std::string& what);
  Status Close();
  uint64_t frames() const { return frames_; }

 private:
  std::unique_ptr<storage::LogWriter> writer_;
  storage::DriveLogValidator validator_;
  uint64_t frames_ = 0;
};

/// A cloud as a scan to pack: its points (float, as read), intensity and rings; no times or labels.
void ScanFromCloud(Cloud&& cloud, storage::LidarScan* scan);

}  // namespace hdmap::tools::internal
