/// @file pose.hpp
/// @brief Rigid-transform helpers shared by every hdmap module.
///
/// Conventions (docs/architecture.md): `T_a_b` maps points of frame b into frame a, stored as
/// `Eigen::Isometry3d` (double, so kilometre-scale translations keep sub-millimetre precision).
/// Euler angles are roll/pitch/yaw about x/y/z with R = Rz(yaw)·Ry(pitch)·Rx(roll), in radians.
#pragma once

#include <Eigen/Geometry>
#include <vector>

namespace hdmap::core {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Pose = Eigen::Isometry3d;
/// A point cloud in some frame: positions only, double precision.
using Points = std::vector<Vec3>;

/// Skew-symmetric matrix [v]x so that [v]x * w = v.cross(w).
inline Mat3 Skew(const Vec3& v) {
  Mat3 m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

/// SO(3) exponential of a rotation vector (axis * angle, rad).
inline Mat3 ExpSO3(const Vec3& w) {
  const double theta = w.norm();
  if (theta < 1e-12) return Mat3::Identity() + Skew(w);
  return Eigen::AngleAxisd(theta, w / theta).toRotationMatrix();
}

/// Rotation from roll/pitch/yaw (rad): R = Rz(yaw)·Ry(pitch)·Rx(roll).
inline Mat3 RotationFromRpy(double roll, double pitch, double yaw) {
  return (Eigen::AngleAxisd(yaw, Vec3::UnitZ()) * Eigen::AngleAxisd(pitch, Vec3::UnitY()) *
          Eigen::AngleAxisd(roll, Vec3::UnitX()))
      .toRotationMatrix();
}

/// Pose from x y z (m) and roll pitch yaw (rad).
inline Pose PoseFromXyzRpy(double x, double y, double z, double roll, double pitch, double yaw) {
  Pose T = Pose::Identity();
  T.linear() = RotationFromRpy(roll, pitch, yaw);
  T.translation() = Vec3(x, y, z);
  return T;
}

/// Angle (rad) of the relative rotation between a and b.
inline double RotationAngle(const Mat3& a, const Mat3& b) {
  const double c = std::clamp(((a.transpose() * b).trace() - 1.0) * 0.5, -1.0, 1.0);
  return std::acos(c);
}

/// Applies T to every point.
inline Points Transformed(const Pose& T, const Points& pts) {
  Points out;
  out.reserve(pts.size());
  for (const auto& p : pts) out.push_back(T * p);
  return out;
}

}  // namespace hdmap::core
