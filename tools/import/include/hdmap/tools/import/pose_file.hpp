/// @file pose_file.hpp
/// @brief Reading and writing trajectory files: TUM, CSV, KITTI odometry poses, and the KITTI
/// calibration files (odometry `calib.txt`, raw `calib_imu_to_velo.txt`).
///
/// Every pose is T_world_body: it maps body points into the file's world frame (metres; the
/// rotation as a unit quaternion or roll/pitch/yaw in radians with R = Rz(yaw)·Ry(pitch)·Rx(roll)).
///
/// - **TUM** (TUM RGB-D benchmark): one pose per line, `timestamp tx ty tz qx qy qz qw`, separated
///   by spaces or tabs; timestamp in seconds; `#` starts a comment; blank lines are skipped.
/// - **CSV**: a header row naming the columns, comma-separated, then one pose per row. Required:
///   `x,y,z` and either `qx,qy,qz,qw` or `roll,pitch,yaw` (radians). Optional time column:
///   `timestamp` or `t` or `time` (seconds) or `timestamp_ns` (integer nanoseconds). Other
///   columns are ignored; column names are case-insensitive and may carry spaces; `#` lines are
///   comments.
/// - **KITTI odometry** (`poses/NN.txt`): 12 numbers per line, the first 3 rows of the 4×4
///   row-major T_cam0(0)_cam0(i); no timestamps.
///
/// Quaternions must have a norm within 1e-3 of 1 (files carry 6 or more digits) and are then
/// normalized; rotation matrices are re-orthonormalized. Errors are INVALID_ARGUMENT with
/// `path:line: what` (a non-numeric field, a wrong field count, a non-finite value, a bad
/// quaternion, decreasing timestamps), NOT_FOUND for a missing file.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::tools {

enum class PoseFormat { kTum, kCsv, kKitti };
/// "tum", "csv", "kitti" → format. INVALID_ARGUMENT otherwise.
Result<PoseFormat> ParsePoseFormat(const std::string& name);

struct StampedPose {
  bool has_time = false;
  double t_s = 0.0;  ///< seconds (TUM, CSV seconds columns)
  int64_t t_ns = 0;  ///< nanoseconds: exact for timestamp_ns columns, else round(t_s · 1e9)
  core::Pose T = core::Pose::Identity();
};

/// Reads a pose file. Timestamps, where present, must not decrease.
Result<std::vector<StampedPose>> ReadPoseFile(const std::string& path, PoseFormat format);
Result<std::vector<StampedPose>> ReadTumPoses(const std::string& path);
Result<std::vector<StampedPose>> ReadCsvPoses(const std::string& path);
Result<std::vector<StampedPose>> ReadKittiPoses(const std::string& path);

/// KITTI odometry `calib.txt`: the `Tr:` line (12 numbers, T_cam0_velo). INVALID_ARGUMENT if absent.
Result<core::Pose> ReadKittiOdometryCalib(const std::string& path);
/// KITTI raw `calib_imu_to_velo.txt`: lines `R: 9 numbers` and `T: 3 numbers`, T_velo_imu.
Result<core::Pose> ReadKittiImuToVelo(const std::string& path);

/// Writes TUM lines `t x y z qx qy qz qw` (t in seconds from t_ns, 9 decimals; 17 significant
/// digits elsewhere), through a temporary file and a rename.
Status WriteTumPoses(const std::string& path, const std::vector<StampedPose>& poses);

/// Pose from a unit quaternion (normalized) and a translation; INVALID_ARGUMENT if the norm is
/// not within `tolerance` of 1 or a value is not finite.
Result<core::Pose> PoseFromQuaternion(double x, double y, double z, double qx, double qy, double qz, double qw,
                                      double tolerance = 1e-3);

}  // namespace hdmap::tools
