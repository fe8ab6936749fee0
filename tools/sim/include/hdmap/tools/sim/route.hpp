/// @file route.hpp
/// @brief The street's centreline (Route) and the ego vehicle's motion along it (Trajectory).
///
/// Route: a planar curve parametrized by arc length s (m), heading
///   psi(s) = psi0 + sum_k a_k sin(2 pi s / L_k + phi_k)
/// (three terms, wavelengths 800/330/150 m scaled by `curviness`): gentle curves with a minimum
/// radius of about 150 m / curviness, never self-intersecting (the heading stays within about
/// +-27 deg * curviness of psi0). s = 0 is at the world origin. Route coordinates (s, d): d is the
/// signed lateral offset, positive to the left of the direction of increasing s.
///
/// Trajectory: the vehicle drives at lane offset d (default -1.75 m: the right lane, right-hand
/// traffic) with speed v(t) = v0 + dv * sin(2 pi t / period) along the centreline, from s = 0.
/// Vehicle frame (T_world_vehicle): origin on the ground below the rear axle, x forward, y left,
/// z up along the terrain normal, plus body pitch/roll from longitudinal/lateral acceleration.
/// Both classes are immutable and thread-safe; poses are exact analytic functions of time.
#pragma once

#include <cstdint>
#include <limits>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/tools/sim/geometry.hpp"
#include "hdmap/tools/sim/ground.hpp"

namespace hdmap::tools::sim {

struct RouteConfig {
  double length_m = 1000.0;  ///< driven length (the world extends `margin_m` beyond both ends)
  double margin_m = 120.0;   ///< world beyond the driven part (what the first/last scans see)
  double curviness = 1.0;    ///< scales the heading amplitudes (0: a straight street; <= 2)
  /// Mean heading of the street (rad from east, counter-clockwise). NaN: drawn from the seed.
  double heading_rad = std::numeric_limits<double>::quiet_NaN();
};

class Route {
 public:
  Route(const RouteConfig& config, uint64_t seed);

  double Heading(double s) const;
  double Curvature(double s) const;  ///< dpsi/ds (1/m, positive turning left)
  /// Centreline point at arc length s (beyond the tabulated range: straight continuation).
  Vec2 Point(double s) const;
  /// World xy of route coordinates (s, d).
  Vec2 ToWorld(double s, double d) const;
  /// Route coordinates of a world xy point (the foot of the perpendicular on the centreline). Exact
  /// for |d| below the minimum curvature radius (~150 m at curviness 1).
  void Project(const Vec2& xy, double* s, double* d) const;
  /// Fast Project on the 1 m centreline polyline (chord error < 1 mm); for surface materials.
  /// `hint`: a polyline segment index near the answer (-1: search), *segment (optional): the answer's.
  void ProjectPolyline(const Vec2& xy, double* s, double* d, int hint = -1, int* segment = nullptr) const;

  double length() const { return config_.length_m; }
  /// Arc-length range of the generated world: [-margin, length + margin].
  double s_begin() const { return -config_.margin_m; }
  double s_end() const { return config_.length_m + config_.margin_m; }
  double mean_heading() const { return psi0_; }
  const RouteConfig& config() const { return config_; }

 private:
  // Integral of (cos psi, sin psi) over [s0, s1] (3-point Gauss-Legendre; |s1 - s0| <= step).
  Vec2 Integrate(double s0, double s1) const;

  RouteConfig config_;
  double psi0_ = 0.0;
  double a_[3], w_[3], phi_[3];
  double table_s0_ = 0.0, table_step_ = 1.0;
  std::vector<Vec2> table_;    // centreline every table_step_ from table_s0_
  std::vector<double> along_;  // projection of table_ onto the mean heading (monotone)
};

struct DriveConfig {
  double speed_mps = 10.0;           ///< mean speed v0 (> 0)
  double speed_variation_mps = 1.0;  ///< dv (0 <= dv < v0)
  double speed_period_s = 30.0;      ///< period of the speed variation (> 0)
  double lane_offset_m = -1.75;      ///< lateral offset d of the vehicle origin
  double pitch_per_accel = 0.006;    ///< body pitch (rad) per m/s^2 of deceleration (nose dips braking)
  double roll_per_accel = 0.006;     ///< body roll (rad) per m/s^2 of lateral acceleration (rolls out of a turn)
};

class Trajectory {
 public:
  Trajectory(const Route* route, const Ground* ground, const DriveConfig& config);

  /// Centreline arc length reached at time t (s after the drive start).
  double ArcLength(double t) const;
  /// Speed along the centreline (m/s) and its derivative.
  double Speed(double t) const;
  double Acceleration(double t) const;
  /// Yaw rate (rad/s) at time t.
  double YawRate(double t) const;
  /// T_world_vehicle at time t.
  core::Pose VehiclePose(double t) const;
  /// Time at which the vehicle reaches centreline arc length s (>= 0).
  double TimeAt(double s) const;
  /// Time to drive the route's length.
  double Duration() const { return duration_; }
  const DriveConfig& config() const { return config_; }

 private:
  const Route* route_;
  const Ground* ground_;
  DriveConfig config_;
  double omega_;
  double duration_;
};

}  // namespace hdmap::tools::sim
