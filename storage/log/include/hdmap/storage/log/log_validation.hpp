/// @file log_validation.hpp
/// @brief Semantic checks of drive-log messages, shared by the log tools and the upload server:
/// a structurally sound chunk (LogReader) can still carry a NaN fix, a latitude of 400 deg, a
/// timestamp of 1970 or a 2 GB point payload. All failures are INVALID_ARGUMENT naming the field.
///
/// Conventions checked (docs/formats.md, "Drive logs"): timestamps in ns since the Unix epoch
/// (UTC); per-point time offsets in seconds after the frame timestamp; SI units; transforms are
/// 4x4 row-major rigid T_a_b (16 values, rotation orthonormal with det +1, last row 0 0 0 1).
///
/// @code
///   FrameLimits limits;                      // defaults suit real and simulated logs
///   DriveLogValidator validator(limits);
///   HDMAP_RETURN_IF_ERROR(validator.CheckHeader(header));
///   HDMAP_RETURN_IF_ERROR(validator.CheckFrame(frame));   // per frame, in log order
/// @endcode
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"
#include "hdmap/v1/common.pb.h"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::storage {

/// Bounds for ValidateHeader / ValidateFrame. Defaults are deliberately loose: they reject garbage,
/// not unusual but real data.
struct FrameLimits {
  int64_t min_timestamp_ns = 631152000LL * 1000000000LL;   ///< 1990-01-01T00:00:00Z
  int64_t max_timestamp_ns = 4102444800LL * 1000000000LL;  ///< 2100-01-01T00:00:00Z
  uint64_t min_points = 1;                                 ///< a frame must carry at least this many points
  uint64_t max_points = 4000000;                           ///< 128 beams x 10 Hz is ~0.3 M; 4 M points = 64 MB of xyzi
  double max_point_range_m = 2000;                         ///< |xyz| of a point in the sensor frame
  bool check_point_values = true;  ///< x, y, z, intensity, time offsets finite and in range (O(points))
  double max_time_offset_s = 1.0;  ///< per-point offsets must be in [0, this]
  double min_height_m = -1000;     ///< GNSS ellipsoidal height range
  double max_height_m = 10000;
  double max_covariance = 1e12;             ///< any covariance entry (m^2 or rad^2)
  double quaternion_norm_tolerance = 1e-3;  ///< | |q| - 1 | of the INS attitude
  double max_speed_mps = 150;               ///< |wheel odometry speed|
  double max_yaw_rate_rps = 10;
  double max_translation_m = 1e7;    ///< |translation| of any transform (UTM northings are < 1e7)
  double rotation_tolerance = 1e-4;  ///< max |R^T R - I| entry and | det R - 1 |
  int64_t max_lidar_gnss_time_offset_ns = 10LL * 1000000000LL;
  size_t max_id_bytes = 256;  ///< log, vehicle, map and sensor ids
  size_t max_sensors = 64;
};

/// Checks a 4x4 row-major rigid transform; `name` is used in messages. An empty transform (no
/// values) is accepted only if `optional`.
Status ValidateTransform(const hdmap::v1::Transform& t, std::string_view name, bool optional,
                         const FrameLimits& limits);

/// format_version 1; log_id non-empty; ids within max_id_bytes; at least one sensor, ids unique
/// and non-empty, each with a valid T_vehicle_sensor; T_vehicle_gnss valid or unset (identity);
/// start time in range; |lidar_gnss_time_offset_ns| bounded.
Status ValidateHeader(const hdmap::v1::DriveLogHeader& header, const FrameLimits& limits);

/// One frame on its own: sensor_id non-empty; timestamp in range; GNSS (if set): finite lat in
/// [-90, 90], lon in [-180, 180], height in range, covariance empty or 9 finite symmetric entries
/// with a non-negative diagonal, a known fix type; INS (if set): finite unit quaternion, covariance
/// as for GNSS; odometry (if set) finite and bounded; T_local_vehicle valid or unset; points:
/// between min_points and max_points, consistent sizes (lidar_points.hpp), and with
/// check_point_values finite coordinates within max_point_range_m, finite intensities and time
/// offsets in [0, max_time_offset_s].
Status ValidateFrame(const hdmap::v1::DriveLogFrame& frame, const FrameLimits& limits);

/// Checks a whole log in order, the one home of the rules between messages: one header first;
/// then frames, each valid on its own (ValidateFrame), its sensor_id declared in the header, index
/// 0, 1, 2, ..., timestamps never going back in time for a sensor; then the end of the log, whose
/// frame count must equal the frames seen; nothing after it. Every failure is INVALID_ARGUMENT
/// ("frame N: ..." for a frame). A failed check leaves the validator unchanged.
///
/// Its state serializes (SaveState / RestoreState) so that a check interrupted mid-log, an upload
/// whose server restarted, resumes where it stopped. Not thread-safe; copyable.
class DriveLogValidator {
 public:
  explicit DriveLogValidator(FrameLimits limits = {}) : limits_(limits) {}
  Status CheckHeader(const hdmap::v1::DriveLogHeader& header);
  Status CheckFrame(const hdmap::v1::DriveLogFrame& frame);
  /// The end-of-log chunk, counting `frame_count` frames.
  Status CheckEnd(uint64_t frame_count);

  bool header_seen() const { return have_header_; }
  bool end_seen() const { return end_seen_; }
  uint64_t frames_checked() const { return next_index_; }

  /// The state as bytes (JSON, format "hdmap-log-validator-1"); limits are not part of it.
  std::string SaveState() const;
  /// Replaces the state by a saved one. DATA_LOSS (the validator unchanged) for bytes that are
  /// not a saved state.
  Status RestoreState(std::string_view saved);

 private:
  FrameLimits limits_;
  bool have_header_ = false;
  bool end_seen_ = false;
  uint64_t next_index_ = 0;
  std::map<std::string, int64_t, std::less<>> last_timestamp_ns_;  // per declared sensor id
};

}  // namespace hdmap::storage
