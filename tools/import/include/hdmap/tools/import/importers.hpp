/// @file importers.hpp
/// @brief Importers that turn existing LiDAR recordings into drive logs (docs/formats.md, "Drive
/// logs"; CLI: `hdmapctl import kitti|sequence`, docs/cli.md).
///
/// - **KITTI raw** (`DATE/DATE_drive_NNNN_sync/`): `velodyne_points/data/*.bin` (float32 x y z i,
///   velodyne frame) with `oxts/data/*.txt` (one record per scan: lat lon alt roll pitch yaw vn ve
///   vf vl vu ax ay az af al au wx wy wz wf wl wu pos_accuracy vel_accuracy navstat numsats
///   posmode velmode orimode, as KITTI's devkit describes) and `DATE/calib_imu_to_velo.txt`
///   (T_velo_imu). The vehicle frame is the OXTS IMU frame (x forward, y left, z up), so
///   T_vehicle_sensor = T_velo_imu⁻¹ and the GNSS antenna sits at the vehicle origin (the OXTS
///   solution is for the IMU). Frames carry GNSS (lat, lon, alt taken as ellipsoidal height;
///   covariance pos_accuracy² on each axis; fix type from posmode), INS (vehicle → ENU =
///   Rz(yaw)·Ry(pitch)·Rx(roll); KITTI's yaw is 0 east, counter-clockwise) and wheel-odometry-like
///   speed (vf) and yaw rate (wu); no T_local_vehicle.
/// - **KITTI odometry** (`sequences/NN/`): `velodyne/*.bin` with a poses file (`poses/NN.txt`,
///   T_cam0(0)_cam0(i)) and `calib.txt` (`Tr` = T_cam0_velo). The vehicle frame is the velodyne
///   frame (T_vehicle_sensor = identity) and each frame carries T_local_vehicle = Tr⁻¹·P_i·Tr in
///   the local frame `kitti_odometry_velo0` (the velodyne frame of scan 0: x forward, y left, z up).
/// - **Sequence**: a folder of `.pcd`, `.ply` or `.bin` clouds (natural file-name order) with a
///   pose file (TUM or CSV, pose_file.hpp), one pose per cloud in the same order. Poses are
///   T_local_sensor (default) or T_local_vehicle; T_vehicle_sensor is given (default identity).
///
/// Per-point times (for deskewing; ImportLogOptions::point_times): KITTI raw scans are not motion
/// compensated, so each point gets its time within the sweep from its azimuth (AzimuthTimeOffsets)
/// over the sweep's duration (`timestamps_end − timestamps_start` per scan when those files are
/// there, else 1 / rate_hz); the frame timestamp is then the sweep start, and the header's
/// lidar_gnss_time_offset_ns says that the OXTS record is for the moment the scanner faced
/// forward (the median of timestamps − timestamps_start, else half a sweep). KITTI odometry scans
/// are compensated by KITTI: no times. Sequences: the clouds' own time field (`time`, `t`,
/// `timestamp`: Cloud::time_s), made relative to the cloud's earliest point; the pose file's time
/// is taken as the sweep start. Intensity and ring are kept where the files have them.
///
/// Timestamps (ns since the Unix epoch, UTC): KITTI raw `velodyne_points/timestamps.txt`
/// (`YYYY-MM-DD HH:MM:SS.fffffffff`, read as UTC; KITTI stamps the moment the scanner faced
/// forward), KITTI odometry `times.txt` (seconds since the sequence start); sequences: the pose
/// file's timestamps. Times before 1990 are taken as relative and added to `start_time_ns`. With
/// no timestamps at all, frames are `1 / rate_hz` apart from `start_time_ns`.
///
/// Every importer checks its inputs before writing (missing files, counts that do not match,
/// malformed records: INVALID_ARGUMENT / NOT_FOUND naming the file and line), validates every
/// message with storage::DriveLogValidator, streams one scan at a time (memory: one scan), and
/// writes through storage::LogWriter (temporary file, rename on success: a failed import leaves
/// no log). Non-finite points are dropped and counted.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "hdmap/tools/import/pose_file.hpp"

namespace hdmap::tools {

/// 2000-01-01T00:00:00Z: where relative timestamps start unless told otherwise.
inline constexpr int64_t kDefaultImportStartTimeNs = 946684800LL * 1000000000LL;
/// Timestamps below this (1990-01-01T00:00:00Z, in ns) are relative.
inline constexpr int64_t kAbsoluteTimeThresholdNs = 631152000LL * 1000000000LL;

/// Where per-point times come from.
enum class PointTimes {
  kAuto,     ///< KITTI raw: the azimuth; KITTI odometry: none; sequences: the clouds' time field if any
  kAzimuth,  ///< the azimuth over one sweep (AzimuthTimeOffsets): spinning LiDARs without a time field
  kNone,     ///< none (the scans are already motion compensated)
};

/// Time offsets of a spinning LiDAR's points within its sweep, from their azimuth φ = atan2(y, x)
/// in the sensor frame: a sensor turning clockwise seen from above (Velodyne; KITTI's HDL-64E)
/// whose sweep starts facing backward (−x) measures φ at (π − φ) / 2π of the sweep, so the offset
/// is that fraction × `sweep_s`, in [0, sweep_s). Non-finite points get 0.
std::vector<float> AzimuthTimeOffsets(const std::vector<Eigen::Vector3f>& xyz, double sweep_s);

/// What goes into the drive-log header (and how the log is written).
struct ImportLogOptions {
  std::string log_id;      ///< "" = the output file name without its extension
  std::string vehicle_id;  ///< free text
  std::string map_id;      ///< the map this drive is meant to update ("" = none)
  std::string sensor_id = "lidar";
  std::string sensor_model;                           ///< "" = a default per importer ("Velodyne HDL-64E" for KITTI)
  uint32_t beams = 0;                                 ///< 0 = a default per importer (64 for KITTI)
  double rate_hz = 10.0;                              ///< nominal scan rate; frame spacing when there are no timestamps
  int64_t start_time_ns = kDefaultImportStartTimeNs;  ///< base of relative / missing timestamps
  int64_t max_frames = -1;                            ///< import at most this many scans (-1 = all)
  PointTimes point_times = PointTimes::kAuto;         ///< per-point times (deskewing)
  bool overwrite = false;                             ///< replace an existing log file
  bool sync = true;                                   ///< fsync the log
};

struct ImportSummary {
  std::string log_path;
  std::string layout;  ///< "kitti-raw", "kitti-odometry", "sequence"
  uint64_t frames = 0;
  uint64_t points = 0;          ///< points written
  uint64_t dropped_points = 0;  ///< non-finite points dropped
  int64_t first_timestamp_ns = 0, last_timestamp_ns = 0;
  std::string local_frame;                ///< header.local_frame ("" when frames carry no pose)
  std::string point_times;                ///< where per-point times came from: "azimuth", a field name, or "none"
  bool intensity = false, rings = false;  ///< whether the frames carry them
  std::vector<std::string> notes;         ///< what was assumed (files found beside the inputs, layouts)
};

struct KittiImportOptions {
  /// Raw: `.../velodyne_points` or `.../velodyne_points/data`; odometry: `sequences/NN/velodyne`.
  std::string velodyne_dir;
  std::string oxts_dir;    ///< raw layout: `.../oxts` or `.../oxts/data`
  std::string poses_file;  ///< odometry layout: `poses/NN.txt`
  /// Raw: calib_imu_to_velo.txt (default: looked up in the drive's parent folder, the date folder);
  /// odometry: calib.txt (default: beside the velodyne folder).
  std::string calib_file;
  /// Default: raw `velodyne_points/timestamps.txt`; odometry `times.txt` (or `timestamps.txt`)
  /// beside the velodyne folder; none found = 1 / rate_hz spacing.
  std::string timestamps_file;
  ImportLogOptions log;
};

/// KITTI raw (oxts_dir set) or odometry (poses_file set) → drive log at `out_log`.
/// INVALID_ARGUMENT when both or neither of oxts_dir / poses_file are given.
Result<ImportSummary> ImportKitti(const KittiImportOptions& options, const std::string& out_log);

struct SequenceImportOptions {
  std::string clouds_dir;  ///< .pcd / .ply / .bin files, natural order of their names
  std::string poses_file;
  PoseFormat format = PoseFormat::kTum;
  BinFields bin_fields = BinFields::kAuto;  ///< layout of .bin clouds
  /// true: the poses are T_local_sensor (a SLAM or GNSS/INS trajectory of the LiDAR);
  /// false: T_local_vehicle.
  bool poses_are_sensor = true;
  core::Pose T_vehicle_sensor = core::Pose::Identity();
  std::string local_frame;  ///< header.local_frame ("" = "sequence:<pose file name>")
  ImportLogOptions log;
};

/// A cloud sequence with one pose per cloud → drive log at `out_log`. INVALID_ARGUMENT if the
/// numbers of clouds and poses differ, or a cloud has no finite point.
Result<ImportSummary> ImportSequence(const SequenceImportOptions& options, const std::string& out_log);

/// Parses a KITTI timestamp line: `YYYY-MM-DD HH:MM:SS[.fraction]` (UTC) or a number of seconds.
/// Sets *absolute to whether it was a date. INVALID_ARGUMENT otherwise.
Result<int64_t> ParseKittiTimestamp(const std::string& text, bool* absolute);

}  // namespace hdmap::tools
