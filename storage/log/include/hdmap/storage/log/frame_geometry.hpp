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
/// expressed in the vehicle frame at the frame timestamp. The motion comes from FrameMotion (wheel
/// odometry, else the log's own poses). A header's `lidar_gnss_time_offset_ns` (the fix taken that
/// long after the frame timestamp) is undone with the same motion.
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

/// Frames closer in time than this give no motion from their poses (too noisy a difference) ...
inline constexpr double kMinPoseMotionDt = 0.02;
/// ... and frames farther apart than this none either (constant velocity no longer holds).
inline constexpr double kMaxPoseMotionDt = 2.0;

/// The vehicle's motion during frame `f`, the one source used for deskewing and for moving a GNSS
/// fix to the frame timestamp: constant velocity from f's T_local_vehicle to `next`'s (the
/// following frame, null at the end of the log) when both carry one and are
/// kMinPoseMotionDt..kMaxPoseMotionDt apart (a trajectory is smoother than wheel odometry); else,
/// for a frame with a pose, `previous` (the motion of the frame before, when valid: the end of the
/// log); else the frame's wheel odometry when it has one; else invalid (no deskew).
core::VehicleMotion FrameMotion(const hdmap::v1::DriveLogFrame& f, const hdmap::v1::DriveLogFrame* next,
                                const core::VehicleMotion& previous);

/// The frame has a GNSS fix (not NONE) and an INS attitude.
bool HasGnssFix(const hdmap::v1::DriveLogFrame& f);

/// Sensors of a log (by id) and the GNSS lever arm, from its header.
struct SensorRig {
  std::map<std::string, core::Pose, std::less<>> T_vehicle_sensor;
  core::Pose T_vehicle_gnss = core::Pose::Identity();
  core::Pose T_map_local = core::Pose::Identity();  ///< the header's anchor of its local frame ...
  bool has_T_map_local = false;                     ///< ... when it sets one
  double gnss_time_offset_s = 0.0;                  ///< header.lidar_gnss_time_offset_ns: t_gnss − t_frame
  static SensorRig FromHeader(const hdmap::v1::DriveLogHeader& header);
};

/// T_map_vehicle at the frame timestamp from the frame's GNSS fix and INS attitude. With a rig
/// whose gnss_time_offset_s is not 0 and a valid `motion` (FrameMotion), the fix is moved from
/// its own time back to the frame timestamp; without motion it is taken as is. Errors:
/// FAILED_PRECONDITION when the frame has no fix (HasGnssFix); the projector's errors (a fix
/// outside its domain).
Result<core::Pose> GnssInsPose(const hdmap::v1::DriveLogFrame& f, const core::MapProjector& projector,
                               const SensorRig& rig, const core::VehicleMotion& motion = {});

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
