#include "hdmap/storage/log/frame_geometry.hpp"

#include <Eigen/Geometry>
#include <cmath>
#include <limits>

namespace hdmap::storage {

using core::Pose;
using core::Vec3;

Pose PoseFromTransform(const hdmap::v1::Transform& t) {
  Pose T = Pose::Identity();
  if (t.m_size() != 16) return T;
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = t.m(r * 4 + c);
  T.linear() = Eigen::Quaterniond(m.block<3, 3>(0, 0)).normalized().toRotationMatrix();
  T.translation() = m.block<3, 1>(0, 3);
  return T;
}

hdmap::v1::Transform TransformFromPose(const Pose& T) {
  hdmap::v1::Transform t;
  const Eigen::Matrix4d m = T.matrix();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) t.add_m(m(r, c));
  return t;
}

core::VehicleMotion MotionFromOdometry(const hdmap::v1::DriveLogFrame& f, double dt) {
  if (!f.has_odometry()) return {};
  return core::MotionFromWheelOdometry(f.odometry().speed_mps(), f.odometry().yaw_rate_rps(), dt);
}

core::VehicleMotion FrameMotion(const hdmap::v1::DriveLogFrame& f, const hdmap::v1::DriveLogFrame* next,
                                const core::VehicleMotion& previous) {
  if (f.has_t_local_vehicle() && next && next->has_t_local_vehicle()) {
    const double dt = static_cast<double>(next->timestamp_ns() - f.timestamp_ns()) * 1e-9;
    if (dt >= kMinPoseMotionDt && dt <= kMaxPoseMotionDt) {
      return core::MotionBetween(PoseFromTransform(f.t_local_vehicle()), PoseFromTransform(next->t_local_vehicle()),
                                 dt);
    }
  }
  // A trajectory's last frame (or one too close to the next) moves as the frame before it did.
  if (f.has_t_local_vehicle() && previous.valid) return previous;
  // A spinning LiDAR's frame is one revolution; the arc's length in time only scales it.
  return f.has_odometry() ? MotionFromOdometry(f, 0.1) : core::VehicleMotion{};
}

bool HasGnssFix(const hdmap::v1::DriveLogFrame& f) {
  return f.has_gnss() && f.gnss().fix_type() != hdmap::v1::GNSS_FIX_NONE && f.has_ins();
}

SensorRig SensorRig::FromHeader(const hdmap::v1::DriveLogHeader& header) {
  SensorRig rig;
  for (const auto& s : header.sensors()) rig.T_vehicle_sensor[s.id()] = PoseFromTransform(s.t_vehicle_sensor());
  if (header.has_t_vehicle_gnss() && header.t_vehicle_gnss().m_size() == 16) {
    rig.T_vehicle_gnss = PoseFromTransform(header.t_vehicle_gnss());
  }
  if (header.has_t_map_local() && header.t_map_local().m_size() == 16) {
    rig.T_map_local = PoseFromTransform(header.t_map_local());
    rig.has_T_map_local = true;
  }
  rig.gnss_time_offset_s = static_cast<double>(header.lidar_gnss_time_offset_ns()) * 1e-9;
  return rig;
}

Result<Pose> GnssInsPose(const hdmap::v1::DriveLogFrame& f, const core::MapProjector& projector, const SensorRig& rig,
                         const core::VehicleMotion& motion) {
  if (!HasGnssFix(f)) {
    return Status::FailedPrecondition("frame " + std::to_string(f.index()) + " has no GNSS fix and INS attitude");
  }
  const auto& g = f.gnss();
  HDMAP_ASSIGN_OR_RETURN(Vec3 p_antenna, projector.Forward(g.latitude_deg(), g.longitude_deg(), g.height_m()));
  HDMAP_ASSIGN_OR_RETURN(core::Mat3 R_map_enu, projector.RotationMapFromEnu(g.latitude_deg(), g.longitude_deg()));
  const Eigen::Quaterniond q(f.ins().qw(), f.ins().qx(), f.ins().qy(), f.ins().qz());
  if (!(q.norm() > 0.5)) {
    return Status::InvalidArgument("frame " + std::to_string(f.index()) + ": INS quaternion is not a rotation");
  }
  Pose T = Pose::Identity();
  T.linear() = R_map_enu * q.normalized().toRotationMatrix();
  T.translation() = p_antenna - T.linear() * rig.T_vehicle_gnss.translation();
  // The fix is T_map_vehicle(t + offset); T_vehicle(t + offset)_vehicle(t) takes it back.
  if (rig.gnss_time_offset_s != 0.0 && motion.valid && motion.dt > 0) {
    T = T * core::InterpolateMotion(motion, -rig.gnss_time_offset_s / motion.dt);
  }
  return T;
}

Result<FramePointStats> FramePoints(const hdmap::v1::DriveLogFrame& f, const SensorRig& rig,
                                    const FramePointOptions& options, const core::VehicleMotion& motion,
                                    core::Points* out, LidarScan* scratch, std::vector<uint8_t>* labels) {
  auto sit = rig.T_vehicle_sensor.find(f.sensor_id());
  if (sit == rig.T_vehicle_sensor.end()) {
    return Status::InvalidArgument("frame " + std::to_string(f.index()) + ": unknown sensor '" + f.sensor_id() + "'");
  }
  const Pose& T_vs = sit->second;
  HDMAP_RETURN_IF_ERROR(UnpackLidarScan(f.points(), scratch));
  FramePointStats st;
  st.read = scratch->size();
  st.deskewed = options.deskew && motion.valid && motion.dt > 0 && !scratch->time_offset.empty();
  out->clear();
  out->reserve(scratch->size());
  if (labels) labels->clear();
  const bool have_labels = scratch->label.size() == scratch->size();
  const double rmin2 = options.min_range_m * options.min_range_m;
  const double rmax2 = options.max_range_m * options.max_range_m;
  // A spinning LiDAR fires its beams together: consecutive points mostly share a time offset, so
  // the interpolated motion is computed once per distinct offset.
  const Eigen::AngleAxisd aa = st.deskewed ? Eigen::AngleAxisd(motion.delta.linear()) : Eigen::AngleAxisd();
  double last_offset = std::numeric_limits<double>::quiet_NaN();
  Pose T_offset = Pose::Identity();
  for (size_t i = 0; i < scratch->size(); ++i) {
    const Vec3 ps = scratch->xyz[i].cast<double>();
    if (!ps.allFinite()) continue;
    const double r2 = ps.squaredNorm();
    if (r2 < rmin2 || (rmax2 > 0 && r2 > rmax2)) continue;
    Vec3 pv = T_vs * ps;
    if (st.deskewed) {
      const double o = scratch->time_offset[i];
      if (std::isfinite(o)) {
        if (o != last_offset) T_offset = core::InterpolateMotion(aa, motion, o / motion.dt), last_offset = o;
        pv = T_offset * pv;
      }
    }
    out->push_back(pv);
    if (labels) labels->push_back(have_labels ? scratch->label[i] : 0);
  }
  st.kept = out->size();
  return st;
}

}  // namespace hdmap::storage
