/// @file frame_geometry.hpp
/// @brief Geometry of a drive-log frame: the sensor rig from the header, a frame's GNSS/INS pose
/// in the map frame, the vehicle's motion over a frame, and the frame's points in the vehicle
/// frame (range-gated, deskewed). Shared by `hdmapctl map build` and the workers, so that a map
/// built from a log and a job registering that log read its frames the same way.
///
/// Conventions (docs/formats.md, "Drive logs"): Transform messages are row-major 4×4 matrices;
/// `T_vehicle_sensor` maps sensor points into the vehicle frame; the INS quaternion is
/// R_enu_vehicle; GNSS fixes are at the antenna, `T_vehicle_gnss` its lever arm.
/// GNSS/INS pose: p_antenna = projector.Forward(lat, lon, h); R_map_vehicle = R_map_enu(lat, lon)
/// · R_enu_vehicle; p_vehicle = p_antenna − R_map_vehicle · t_vehicle_gnss.
/// Deskewing: a frame's timestamp is its first point's time; a point taken `o` seconds later is
/// moved by the vehicle's motion over `o` (T_v(0)_v(o), interpolated on SE(3)), so every point is
/// expressed in the vehicle frame at the frame timestamp.
#pragma once

#include <map>
#include <optional>
#include <string>

#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/core/geometry/motion.hpp"
#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::storage {

/// A Transform message as a pose (the rotation re-orthonormalized). Callers validate the message
/// first (16 finite values; DriveLogValidator).
core::Pose PoseFromTransform(const hdmap::v1::Transform& t);
/// A pose as a Transform message (its 4×4 matrix, row-major).
hdmap::v1::Transform TransformFromPose(const core::Pose& T);

/// Motion from the frame's wheel odometry (speed, yaw rate: a planar arc), invalid without it.
/// (core::MotionFromWheelOdometry over the frame's odometry message).
core::VehicleMotion MotionFromOdometry(const hdmap::v1::DriveLogFrame& f, double dt);

/// The frame has a GNSS fix (not NONE) and an INS attitude.
bool HasGnssFix(const hdmap::v1::DriveLogFrame& f);

/// Sensors of a log (by id) and the GNSS lever arm, from its header.
struct SensorRig {
  std::map<std::string, core::Pose, std::less<>> T_vehicle_sensor;
  core::Pose T_vehicle_gnss = core::Pose::Identity();
  core::Pose T_map_local = core::Pose::Identity();  ///< the header's anchor of its local frame ...
  bool has_T_map_local = false;                     ///< ... when it sets one
  static SensorRig FromHeader(const hdmap::v1::DriveLogHeader& header);
};

/// T_map_vehicle of a frame from its GNSS fix and INS attitude. Errors: FAILED_PRECONDITION
/// when the frame has no fix (HasGnssFix); the projector's errors (a fix outside its domain).
Result<core::Pose> GnssInsPose(const hdmap::v1::DriveLogFrame& f, const core::MapProjector& projector,
                               const SensorRig& rig);

struct FramePointOptions {
  double min_range_m = 0.0;  ///< points closer to the sensor are dropped (0 = keep)
  double max_range_m = 0.0;  ///< points farther from the sensor are dropped (0 = keep)
  bool deskew = true;        ///< use per-point time offsets when the frame has them and motion is valid
};

/// What FramePoints did.
struct FramePointStats {
  size_t read = 0;  ///< points in the frame
  size_t kept = 0;  ///< after the range gate and non-finite removal
  bool deskewed = false;
};

/// The frame's points in the vehicle frame at its timestamp (appended to `*out`, which is cleared
/// first). `scratch` is reused between calls. `labels` (optional): the per-point labels of the
/// kept points, in the same order (0 where the frame has none). Errors: INVALID_ARGUMENT for a
/// sensor id not in the rig; DATA_LOSS for a malformed point payload.
Result<FramePointStats> FramePoints(const hdmap::v1::DriveLogFrame& f, const SensorRig& rig,
                                    const FramePointOptions& options, const core::VehicleMotion& motion,
                                    core::Points* out, LidarScan* scratch, std::vector<uint8_t>* labels = nullptr);

}  // namespace hdmap::storage
