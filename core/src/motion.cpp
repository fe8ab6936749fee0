#include "hdmap/core/geometry/motion.hpp"

#include <cmath>

namespace hdmap::core {

Pose InterpolateMotion(const VehicleMotion& m, double s) {
  return InterpolateMotion(Eigen::AngleAxisd(m.delta.linear()), m, s);
}

Pose InterpolateMotion(const Eigen::AngleAxisd& aa, const VehicleMotion& m, double s) {
  Pose T = Pose::Identity();
  T.linear() = Eigen::AngleAxisd(aa.angle() * s, aa.axis()).toRotationMatrix();
  T.translation() = m.delta.translation() * s;
  return T;
}

VehicleMotion MotionFromWheelOdometry(double speed_mps, double yaw_rate_rps, double dt) {
  VehicleMotion m;
  if (!(dt > 0) || !std::isfinite(speed_mps) || !std::isfinite(yaw_rate_rps)) return m;
  const double yaw = yaw_rate_rps * dt;
  m.delta.linear() = RotationFromRpy(0, 0, yaw);
  m.delta.translation() = Vec3(speed_mps * dt * std::cos(yaw / 2), speed_mps * dt * std::sin(yaw / 2), 0.0);
  m.dt = dt;
  m.valid = true;
  return m;
}

VehicleMotion MotionBetween(const Pose& a, const Pose& b, double dt_ab) {
  VehicleMotion m;
  if (!(dt_ab > 0)) return m;
  m.delta = a.inverse() * b;
  m.dt = dt_ab;
  m.valid = true;
  return m;
}

}  // namespace hdmap::core
