/// @file motion.hpp
/// @brief The vehicle's motion over an interval, T_vehicle(t0)_vehicle(t0 + dt): from wheel
/// odometry (a planar arc), from two poses (constant velocity), and interpolated on SE(3) for
/// deskewing and prediction. Pure functions; units m, rad, s.
#pragma once

#include "hdmap/core/geometry/pose.hpp"

namespace hdmap::core {

/// T_vehicle(t0)_vehicle(t0 + dt); `valid` false when nothing was known.
struct VehicleMotion {
  Pose delta = Pose::Identity();
  double dt = 0.0;
  bool valid = false;
};

/// T_v(0)_v(s·dt) for a fraction s (any real: linear in the rotation angle and the translation,
/// which extrapolates beyond [0, 1]).
Pose InterpolateMotion(const VehicleMotion& m, double s);
/// The same with m.delta's rotation given as angle-axis (computed once for many fractions).
Pose InterpolateMotion(const Eigen::AngleAxisd& rotation, const VehicleMotion& m, double s);
/// A planar arc at `speed_mps` and `yaw_rate_rps` over `dt` s; invalid for dt ≤ 0 or non-finite
/// inputs.
VehicleMotion MotionFromWheelOdometry(double speed_mps, double yaw_rate_rps, double dt);
/// Constant velocity: the motion between two poses `dt_ab` apart (invalid for dt_ab ≤ 0).
VehicleMotion MotionBetween(const Pose& a, const Pose& b, double dt_ab);

}  // namespace hdmap::core
