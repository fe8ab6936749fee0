/// @file sensors.hpp
/// @brief Sensor models of the simulator: a spinning multi-beam LiDAR, a GNSS receiver with white
/// noise plus a slowly varying bias, and an INS attitude with noise.
///
/// LiDAR (frame: x forward, y left, z up; mounted by T_vehicle_sensor):
/// - `beams` rings at elevations spaced evenly over [vfov_min, vfov_max]; columns every
///   `azimuth_resolution_deg`, all beams of a column fire together. A sweep lasts 1 / rate_hz and
///   starts (column 0) facing backwards (azimuth +180 deg), turning clockwise seen from above
///   (azimuth decreasing): column c fires at t0 + c / (columns * rate_hz) at azimuth pi - c * res.
/// - Each ray is cast from the sensor pose *at its firing time* (the vehicle moves during the
///   sweep) and its point is reported in that instantaneous sensor frame: raw, not deskewed.
/// - Return model: range noise N(0, range_noise_sigma_m) (+ foliage_extra_sigma_m on foliage),
///   dropout with `dropout_probability`, no return beyond max_range_m or below min_range_m, and no
///   return when the received power reflectivity * |cos(incidence)| * (10 m / range)^2 falls below
///   min_return_power (dark, grazing, far surfaces). Intensity = reflectivity * (0.35 + 0.65
///   |cos(incidence)|) + N(0, intensity_noise_sigma), clamped to [0, 1].
///
/// GNSS (per frame, at the frame timestamp, antenna at T_vehicle_gnss): error in the local ENU
/// frame at the fix = white N(0, diag(sh^2, sh^2, sv^2)) + bias b, where each bias axis is a
/// first-order Gauss-Markov process b_{k+1} = phi b_k + sqrt(1 - phi^2) sigma_b w_k,
/// phi = exp(-dt / tau), started from its stationary distribution (so std(b) = sigma_b always).
/// The reported covariance is the error's total variance diag(sh^2 + sbh^2, ..., sv^2 + sbv^2).
///
/// Attitude (per frame): roll, pitch, yaw of R_enu_vehicle (R = Rz(yaw) Ry(pitch) Rx(roll)) plus
/// white N(0, sigma^2) per angle plus a Gauss-Markov bias per angle (default 0); reported as a
/// quaternion vehicle -> ENU at the fix with covariance diag(sigma^2 + sigma_bias^2) (rad^2).
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/tools/sim/geometry.hpp"
#include "hdmap/tools/sim/rng.hpp"

namespace hdmap::tools::sim {

struct LidarConfig {
  int beams = 64;         ///< 16, 32, 64 or 128
  double rate_hz = 10.0;  ///< sweeps per second
  /// Vertical field of view (deg). NaN: the preset of `beams`: 16 [-15, 15], 32 [-25, 15],
  /// 64 [-24.8, 2.0] (HDL-64E), 128 [-25, 15].
  double vfov_min_deg = std::numeric_limits<double>::quiet_NaN();
  double vfov_max_deg = std::numeric_limits<double>::quiet_NaN();
  double azimuth_resolution_deg = 0.2;  ///< column spacing (0.2 deg: 1800 columns)
  double range_noise_sigma_m = 0.02;
  double foliage_extra_sigma_m = 0.05;  ///< added (in quadrature) on tree crowns
  double dropout_probability = 0.01;
  double max_range_m = 120.0;
  double min_range_m = 1.0;
  double min_return_power = 0.0004;
  double intensity_noise_sigma = 0.02;
  /// Mounting: x y z (m) and roll pitch yaw (rad) of T_vehicle_sensor.
  double mount_x = 1.2, mount_y = 0.0, mount_z = 1.85, mount_roll = 0.0, mount_pitch = 0.0, mount_yaw = 0.0;
  std::string sensor_id = "lidar_top";
  std::string model;  ///< "" = "hdmap-sim-<beams>"
};

/// Per-beam elevations and per-column azimuths of a LidarConfig (rad), with their trig.
struct LidarGeometry {
  std::vector<double> elevation, cos_el, sin_el;  // per beam, ascending
  std::vector<double> azimuth, cos_az, sin_az;    // per column
  double vfov_min = 0, vfov_max = 0;              // rad
  int columns = 0;
  core::Pose T_vehicle_sensor = core::Pose::Identity();
  /// Unit ray direction of (beam, column) in the sensor frame.
  Vec3 Direction(int beam, int column) const {
    return {cos_el[beam] * cos_az[column], cos_el[beam] * sin_az[column], sin_el[beam]};
  }
};
LidarGeometry MakeLidarGeometry(const LidarConfig& config);

struct GnssConfig {
  double horizontal_sigma_m = 1.5;       ///< white noise per horizontal axis
  double vertical_sigma_m = 2.5;         ///< white noise, up
  double bias_horizontal_sigma_m = 0.8;  ///< stationary std of the bias per horizontal axis
  double bias_vertical_sigma_m = 1.2;
  double bias_time_constant_s = 120.0;  ///< tau of the Gauss-Markov bias (> 0)
  int fix_type = 1;                     ///< hdmap.v1.GnssFixType reported (1 = SINGLE)
  /// Antenna position in the vehicle frame (T_vehicle_gnss translation, m).
  double antenna_x = 0.3, antenna_y = 0.0, antenna_z = 1.9;
};

struct AttitudeConfig {
  double roll_sigma_deg = 0.1, pitch_sigma_deg = 0.1, yaw_sigma_deg = 0.5;  ///< white noise
  double bias_sigma_deg = 0.0;  ///< stationary std of a Gauss-Markov bias per angle
  double bias_time_constant_s = 60.0;
};

/// Sequential GNSS position error process. Deterministic per seed; one instance per drive.
class GnssErrorModel {
 public:
  GnssErrorModel(const GnssConfig& config, uint64_t seed);
  /// Error (m, local ENU at the fix) of the next fix, `dt` seconds after the previous one (the
  /// first call ignores dt). Also returns the bias part.
  Vec3 Next(double dt, Vec3* bias = nullptr);
  /// Reported position covariance (ENU, m^2, diagonal).
  Vec3 Variance() const;

 private:
  GnssConfig config_;
  Rng rng_;
  Vec3 bias_ = Vec3::Zero();
  bool first_ = true;
};

/// Sequential attitude error process (roll, pitch, yaw in rad).
class AttitudeErrorModel {
 public:
  AttitudeErrorModel(const AttitudeConfig& config, uint64_t seed);
  Vec3 Next(double dt);
  Vec3 Variance() const;  ///< rad^2 per angle

 private:
  AttitudeConfig config_;
  Rng rng_;
  Vec3 bias_ = Vec3::Zero();
  bool first_ = true;
};

/// roll, pitch, yaw (rad) of a rotation R = Rz(yaw) Ry(pitch) Rx(roll).
Vec3 RpyFromRotation(const core::Mat3& R);

}  // namespace hdmap::tools::sim
