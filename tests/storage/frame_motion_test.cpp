// storage::FrameMotion (the one motion source for deskewing and for moving a GNSS fix) and the
// header's lidar_gnss_time_offset_ns in SensorRig.
#include <gtest/gtest.h>

#include "hdmap/storage/log/frame_geometry.hpp"

namespace hdmap::storage {
namespace {

hdmap::v1::DriveLogFrame FrameAt(double t_s, const core::Pose* T_local_vehicle, bool odometry) {
  hdmap::v1::DriveLogFrame f;
  f.set_timestamp_ns(1700000000LL * 1000000000LL + static_cast<int64_t>(t_s * 1e9));
  if (T_local_vehicle) *f.mutable_t_local_vehicle() = TransformFromPose(*T_local_vehicle);
  if (odometry) {
    f.mutable_odometry()->set_speed_mps(5.0);
    f.mutable_odometry()->set_yaw_rate_rps(0.0);
  }
  return f;
}

double Speed(const core::VehicleMotion& m) { return m.delta.translation().norm() / m.dt; }

TEST(FrameMotion, PosesBeforeOdometryThenThePreviousMotionThenNothing) {
  const core::Pose a = core::PoseFromXyzRpy(0, 0, 0, 0, 0, 0), b = core::PoseFromXyzRpy(2, 0, 0, 0, 0, 0.1);
  // Poses 0.2 s apart: constant velocity between them (10 m/s), though odometry says 5 m/s.
  const auto f0 = FrameAt(0.0, &a, true), f1 = FrameAt(0.2, &b, true);
  const core::VehicleMotion m = FrameMotion(f0, &f1, {});
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(Speed(m), 10.0, 1e-9);
  EXPECT_NEAR(Eigen::AngleAxisd(m.delta.linear()).angle(), 0.1, 1e-9);
  // The last frame of a trajectory moves as the one before it.
  const core::VehicleMotion last = FrameMotion(f1, nullptr, m);
  EXPECT_NEAR(Speed(last), 10.0, 1e-9);
  // Too far apart for constant velocity (keyframes 3 s apart), no previous: the odometry.
  const auto f_far = FrameAt(3.2, &b, true);
  const core::VehicleMotion odo = FrameMotion(f0, &f_far, {});
  ASSERT_TRUE(odo.valid);
  EXPECT_NEAR(Speed(odo), 5.0, 1e-9);
  // Neither poses nor odometry: no motion (no deskew), whatever came before.
  const auto bare = FrameAt(0.0, nullptr, false), bare_next = FrameAt(0.1, nullptr, false);
  EXPECT_FALSE(FrameMotion(bare, &bare_next, m).valid);
  // A GNSS log with odometry: the odometry, the frame after notwithstanding.
  const auto g0 = FrameAt(0.0, nullptr, true), g1 = FrameAt(0.1, nullptr, true);
  EXPECT_NEAR(Speed(FrameMotion(g0, &g1, {})), 5.0, 1e-9);
  // Frames too close in time (a duplicated stamp) give no pose motion: the previous one.
  const auto f_dup = FrameAt(0.01, &b, false);
  EXPECT_NEAR(Speed(FrameMotion(FrameAt(0.0, &a, false), &f_dup, m)), 10.0, 1e-9);
}

TEST(FrameMotion, TheHeaderGnssTimeOffsetReachesTheRig) {
  hdmap::v1::DriveLogHeader h;
  h.set_lidar_gnss_time_offset_ns(50000000);
  EXPECT_DOUBLE_EQ(SensorRig::FromHeader(h).gnss_time_offset_s, 0.05);
  EXPECT_DOUBLE_EQ(SensorRig::FromHeader(hdmap::v1::DriveLogHeader()).gnss_time_offset_s, 0.0);
}

}  // namespace
}  // namespace hdmap::storage
