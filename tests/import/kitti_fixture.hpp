// KITTI-layout fixtures (raw: velodyne_points + oxts + calib_imu_to_velo.txt; odometry: velodyne +
// poses + calib.txt) generated from the street scene and known vehicle poses.
#pragma once

#include <string>
#include <vector>

#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/core/geometry/motion.hpp"
#include "import_fixtures.hpp"

namespace hdmap::testing {

/// The world frame of the fixtures: LocalCartesian at a point in Karlsruhe (ellipsoidal heights).
inline core::ProjectorInfo FixtureWorld() {
  core::ProjectorInfo info;
  info.projector_type = core::ProjectorType::kLocalCartesian;
  info.map_origin = {49.011, 8.4165, 115.0};
  return info;
}

inline Vec3 RpyOf(const core::Mat3& R) {
  return {std::atan2(R(2, 1), R(2, 2)), -std::asin(std::clamp(R(2, 0), -1.0, 1.0)), std::atan2(R(1, 0), R(0, 0))};
}

struct KittiRaw {
  std::string date_dir, drive_dir, velodyne_dir, oxts_dir;
  std::vector<Pose> T_world_vehicle;
  Pose T_velo_imu;
  std::vector<Points> scans;  // velodyne frame
  std::vector<int64_t> timestamps_ns;
  std::vector<double> lat, lon, alt;  // as written
};

/// A KITTI date line (`YYYY-MM-DD HH:MM:SS.fffffffff`, UTC) for a time in ns.
inline std::string KittiDate(int64_t t) {
  const int64_t s = t / 1000000000LL, ns = t % 1000000000LL;
  const time_t tt = static_cast<time_t>(s);
  std::tm tm{};
  gmtime_r(&tt, &tm);
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%04d-%02d-%02d %02d:%02d:%02d.%09lld\n", tm.tm_year + 1900, tm.tm_mon + 1,
                tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<long long>(ns));
  return buf;
}

/// The folders, calibration and OXTS records of a KITTI raw drive: DATE/DATE_drive_0001_sync/
/// {velodyne_points/data, oxts/data} + DATE/calib_imu_to_velo.txt. The OXTS record i is for
/// T_world_vehicle[i] (speed 10 m/s, yaw rate 0.1 rad/s).
inline KittiRaw KittiRawLayout(const std::string& root, const std::vector<Pose>& T_world_vehicle) {
  KittiRaw k;
  k.date_dir = root + "/2011_09_26";
  k.drive_dir = k.date_dir + "/2011_09_26_drive_0001_sync";
  k.velodyne_dir = k.drive_dir + "/velodyne_points";
  k.oxts_dir = k.drive_dir + "/oxts";
  Mkdir(k.velodyne_dir + "/data");
  Mkdir(k.oxts_dir + "/data");
  k.T_velo_imu = KittiTVeloImu();
  WriteText(k.date_dir + "/calib_imu_to_velo.txt", KittiImuToVeloText(k.T_velo_imu));
  auto proj = core::MapProjector::Create(FixtureWorld());
  if (!proj.ok()) throw std::runtime_error(proj.status().ToString());
  k.T_world_vehicle = T_world_vehicle;
  for (size_t i = 0; i < T_world_vehicle.size(); ++i) {
    auto g = proj->Reverse(k.T_world_vehicle[i].translation());
    auto R_map_enu = proj->RotationMapFromEnu(g->lat_deg, g->lon_deg);
    const Vec3 rpy = RpyOf(R_map_enu->transpose() * k.T_world_vehicle[i].linear());
    char line[1024];
    std::snprintf(line, sizeof(line),
                  "%.12f %.12f %.9f %.12f %.12f %.12f 0.1 9.9 10.0 0.0 0.0 0.1 0.2 9.8 0.1 0.2 9.8 0.001 0.002 0.1 "
                  "0.001 0.002 0.1 0.05 0.02 4 10 6 6 6\n",
                  g->lat_deg, g->lon_deg, g->height_m, rpy.x(), rpy.y(), rpy.z());
    WriteText(k.oxts_dir + "/data/" + Frame10(static_cast<int>(i)) + ".txt", line);
    k.lat.push_back(g->lat_deg);
    k.lon.push_back(g->lon_deg);
    k.alt.push_back(g->height_m);
  }
  return k;
}

/// DATE/DATE_drive_0001_sync/{velodyne_points/{data,timestamps.txt},oxts/data} + DATE/calib_imu_to_velo.txt.
/// The scans are snapshots (no motion during a sweep).
inline KittiRaw MakeKittiRaw(const std::string& root, int n, bool timestamps = true) {
  KittiRaw k = KittiRawLayout(root, DrivePoses(n));
  std::string ts;
  for (int i = 0; i < n; ++i) {
    const Pose T_world_velo = k.T_world_vehicle[i] * k.T_velo_imu.inverse();
    k.scans.push_back(ScanFrom(T_world_velo, 100 + i));
    WriteBin(k.velodyne_dir + "/data/" + Frame10(i) + ".bin", k.scans.back());
    // 2011-09-26 13:02:25.964389445 + i · 0.103 s (KITTI stamps are not exactly 10 Hz).
    const int64_t t = 1317042145LL * 1000000000LL + 964389445LL + static_cast<int64_t>(i) * 103000000LL;
    k.timestamps_ns.push_back(t);
    ts += KittiDate(t);
  }
  if (timestamps) WriteText(k.velodyne_dir + "/timestamps.txt", ts);
  return k;
}

/// A KITTI raw drive recorded as a moving HDL-64E records it: the vehicle drives an arc at the
/// OXTS record's 10 m/s and 0.1 rad/s, each sweep turns clockwise from facing backward over
/// `sweep_s[i]`, and each scene point is measured at the moment the beam's azimuth passes it (in
/// the sensor frame of that moment). timestamps_start/end.txt bound the sweeps, timestamps.txt
/// (and the OXTS record) is mid-sweep.
struct SkewedKittiRaw {
  KittiRaw k;
  std::vector<int64_t> start_ns, forward_ns;
  std::vector<Pose> T_world_vehicle_at_start;
  std::vector<Points> world;  // per scan, the scene point each scan point measured (same order)
};

inline SkewedKittiRaw MakeSkewedKittiRaw(const std::string& root, int n) {
  const double v = 10.0, w = 0.1;
  const Pose P0 = core::PoseFromXyzRpy(-12, -1, 0, 0, 0, 0);
  auto at = [&](double t) { return P0 * core::MotionFromWheelOdometry(v, w, t).delta; };
  SkewedKittiRaw out;
  const int64_t t0 = 1317042145LL * 1000000000LL + 964389445LL;
  std::vector<double> sweep;
  std::vector<Pose> forward;
  for (int i = 0; i < n; ++i) {
    out.start_ns.push_back(t0 + static_cast<int64_t>(i) * 103000000LL);
    sweep.push_back(0.0995 + 0.0005 * (i % 3));  // s: sweeps are not exactly 10 Hz either
    out.forward_ns.push_back(out.start_ns[i] + static_cast<int64_t>(std::llround(sweep[i] * 0.5e9)));
    const double ts = static_cast<double>(out.start_ns[i] - t0) * 1e-9;
    out.T_world_vehicle_at_start.push_back(at(ts));
    forward.push_back(at(ts + sweep[i] * 0.5));
  }
  out.k = KittiRawLayout(root, forward);
  const Pose T_vehicle_velo = out.k.T_velo_imu.inverse();
  std::string ts_mid, ts_start, ts_end;
  for (int i = 0; i < n; ++i) {
    const double t_start = static_cast<double>(out.start_ns[i] - t0) * 1e-9;
    Points scan, world;
    for (const Vec3& p : RichStreet(100 + i)) {
      // The moment the azimuth passes p: a fixed point t = start + frac(azimuth of p at t) · sweep.
      // Points it does not settle for (at the seam behind, where the sweep begins and ends) are
      // not measured.
      auto time_of = [&](const Vec3& q) {
        return t_start + std::min((M_PI - std::atan2(q.y(), q.x())) / (2 * M_PI), 1.0 - 1e-9) * sweep[i];
      };
      double t = t_start + 0.5 * sweep[i];
      for (int it = 0; it < 6; ++it) t = time_of((at(t) * T_vehicle_velo).inverse() * p);
      const Vec3 q = (at(t) * T_vehicle_velo).inverse() * p;
      if (std::abs(time_of(q) - t) > 1e-7) continue;
      if (q.norm() > 30.0 || q.norm() <= 1.0) continue;
      scan.push_back(q.cast<float>().cast<double>());
      world.push_back(p);
    }
    WriteBin(out.k.velodyne_dir + "/data/" + Frame10(i) + ".bin", scan);
    out.k.scans.push_back(std::move(scan));
    out.world.push_back(std::move(world));
    out.k.timestamps_ns.push_back(out.forward_ns[i]);
    ts_mid += KittiDate(out.forward_ns[i]);
    ts_start += KittiDate(out.start_ns[i]);
    ts_end += KittiDate(out.start_ns[i] + static_cast<int64_t>(std::llround(sweep[i] * 1e9)));
  }
  WriteText(out.k.velodyne_dir + "/timestamps.txt", ts_mid);
  WriteText(out.k.velodyne_dir + "/timestamps_start.txt", ts_start);
  WriteText(out.k.velodyne_dir + "/timestamps_end.txt", ts_end);
  return out;
}

/// KITTI odometry's velodyne → cam0 calibration (sequence 00), re-orthonormalized.
inline Pose KittiTr() {
  Eigen::Matrix3d R;
  R << 4.276802385584e-04, -9.999672484946e-01, -8.084491683471e-03, -7.210626507497e-03, 8.081198471645e-03,
      -9.999413164504e-01, 9.999738645903e-01, 4.859485810390e-04, -7.206933692422e-03;
  Pose T = Pose::Identity();
  T.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
  T.translation() = Vec3(-1.198459927713e-02, -5.403984729748e-02, -2.921968648686e-01);
  return T;
}

struct KittiOdometry {
  std::string seq_dir, velodyne_dir, poses_file;
  std::vector<Pose> T_velo0_velo;  // the poses the importer must produce
  std::vector<Points> scans;
};

/// sequences/07/{velodyne/*.bin,calib.txt,times.txt} + poses/07.txt.
inline KittiOdometry MakeKittiOdometry(const std::string& root, int n) {
  KittiOdometry k;
  k.seq_dir = root + "/sequences/07";
  k.velodyne_dir = k.seq_dir + "/velodyne";
  Mkdir(k.velodyne_dir);
  Mkdir(root + "/poses");
  k.poses_file = root + "/poses/07.txt";
  const Pose Tr = KittiTr();
  WriteText(k.seq_dir + "/calib.txt",
            "P0: 7.188560000000e+02 0 6.071928000000e+02 0 0 7.188560000000e+02 1.852157000000e+02 0 0 0 1 0\n"
            "P1: 7.188560000000e+02 0 6.071928000000e+02 -3.861448000000e+02 0 7.188560000000e+02 "
            "1.852157000000e+02 0 0 0 1 0\nTr: " +
                Matrix3x4Text(Tr) + "\n");
  const std::vector<Pose> T_world_velo = DrivePoses(n);
  std::string poses, times;
  for (int i = 0; i < n; ++i) {
    k.T_velo0_velo.push_back(T_world_velo[0].inverse() * T_world_velo[i]);
    poses += Matrix3x4Text(Tr * k.T_velo0_velo.back() * Tr.inverse()) + "\n";
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%e\n", 0.1036 * i);
    times += buf;
    char name[16];
    std::snprintf(name, sizeof(name), "%06d.bin", i);
    k.scans.push_back(ScanFrom(T_world_velo[i], 200 + i));
    WriteBin(k.velodyne_dir + "/" + name, k.scans.back());
  }
  WriteText(k.poses_file, poses);
  WriteText(k.seq_dir + "/times.txt", times);
  return k;
}

}  // namespace hdmap::testing
