// Drive-log importers (tools/import importers.hpp) on fixtures the tests write: KITTI raw and
// odometry layouts, PCD and .bin sequences with CSV and TUM poses, and bad input.
#include <gtest/gtest.h>

#include <filesystem>

#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "hdmap/tools/import/importers.hpp"
#include "kitti_fixture.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using testing::LogContents;
using testing::PoseOf;
using testing::ReadLog;

ImportLogOptions Fast() {
  ImportLogOptions o;
  o.sync = false;
  return o;
}

void ExpectScan(const hdmap::v1::DriveLogFrame& f, const core::Points& want, bool intensity) {
  auto scan = storage::UnpackLidarScan(f.points());
  ASSERT_TRUE(scan.ok());
  ASSERT_EQ(scan->size(), want.size());
  for (size_t i = 0; i < want.size(); i += 97) {
    EXPECT_EQ(scan->xyz[i].cast<double>(), want[i]) << i;
    EXPECT_EQ(scan->intensity[i], intensity ? static_cast<float>(i % 100) / 100.0f : 0.0f);
  }
}

TEST(KittiRawImport, GnssInsAndExtrinsicsComeThrough) {
  testing::TempDir tmp;
  const auto k = testing::MakeKittiRaw(tmp.path(), 4);
  KittiImportOptions o;
  o.velodyne_dir = k.velodyne_dir;
  o.oxts_dir = k.oxts_dir;
  o.log = Fast();
  o.log.point_times = PointTimes::kNone;  // these fixture scans are snapshots
  const std::string out = tmp.path() + "/raw.hdlog";
  auto r = ImportKitti(o, out);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->layout, "kitti-raw");
  EXPECT_EQ(r->frames, 4u);
  const LogContents log = ReadLog(out);
  EXPECT_EQ(log.header.log_id(), "raw");
  EXPECT_EQ(log.header.local_frame(), "");
  EXPECT_EQ(log.header.sensors(0).model(), "Velodyne HDL-64E");
  EXPECT_EQ(log.header.sensors(0).beams(), 64u);
  EXPECT_EQ(log.header.source(), "kitti raw 2011_09_26_drive_0001_sync");
  // T_vehicle_sensor = T_velo_imu⁻¹ (the vehicle frame is the IMU's).
  EXPECT_LT(testing::TransErr(PoseOf(log.header.sensors(0).t_vehicle_sensor()), k.T_velo_imu.inverse()), 1e-12);
  ASSERT_EQ(log.frames.size(), 4u);
  auto proj = core::MapProjector::Create(testing::FixtureWorld());
  ASSERT_TRUE(proj.ok());
  for (size_t i = 0; i < 4; ++i) {
    const auto& f = log.frames[i];
    EXPECT_EQ(f.index(), i);
    EXPECT_EQ(f.timestamp_ns(), k.timestamps_ns[i]);  // nanoseconds exact from the date strings
    EXPECT_FALSE(f.has_t_local_vehicle());
    EXPECT_NEAR(f.gnss().latitude_deg(), k.lat[i], 1e-12);
    EXPECT_NEAR(f.gnss().longitude_deg(), k.lon[i], 1e-12);
    EXPECT_NEAR(f.gnss().height_m(), k.alt[i], 1e-9);
    EXPECT_EQ(f.gnss().fix_type(), hdmap::v1::GNSS_FIX_RTK_FIXED);  // posmode 6
    EXPECT_DOUBLE_EQ(f.gnss().position_covariance(0), 0.05 * 0.05);
    // The INS attitude reproduces the vehicle's orientation in the world frame.
    const Eigen::Quaterniond q(f.ins().qw(), f.ins().qx(), f.ins().qy(), f.ins().qz());
    auto R_map_enu = proj->RotationMapFromEnu(f.gnss().latitude_deg(), f.gnss().longitude_deg());
    const core::Mat3 R_err = (*R_map_enu * q.toRotationMatrix()).transpose() * k.T_world_vehicle[i].linear();
    EXPECT_LT(Eigen::AngleAxisd(Eigen::Quaterniond(R_err)).angle(), 1e-9);
    EXPECT_DOUBLE_EQ(f.odometry().speed_mps(), 10.0);
    ExpectScan(f, k.scans[i], true);
  }
}

TEST(KittiRawImport, WithoutTimestampsFramesAreTenHertzApart) {
  testing::TempDir tmp;
  const auto k = testing::MakeKittiRaw(tmp.path(), 3, /*timestamps=*/false);
  KittiImportOptions o;
  o.velodyne_dir = k.velodyne_dir + "/data";  // the data folder itself works too
  o.oxts_dir = k.oxts_dir + "/data";
  o.log = Fast();
  o.log.start_time_ns = testing::kFixtureT0;
  auto r = ImportKitti(o, tmp.path() + "/raw.hdlog");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const LogContents log = ReadLog(tmp.path() + "/raw.hdlog");
  // By default the frames carry per-point times: each starts half a sweep before its (mid-sweep)
  // KITTI time, and the header says the OXTS records are that much later.
  EXPECT_EQ(r->point_times, "azimuth");
  EXPECT_EQ(log.header.lidar_gnss_time_offset_ns(), 50000000);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(log.frames[i].timestamp_ns(), testing::kFixtureT0 + int64_t(i) * 100000000 - 50000000);
    EXPECT_FALSE(log.frames[i].points().time_offsets().empty());
  }
}

TEST(KittiRawImport, SweepsAreDeskewedAndTheFixIsMovedToTheSweepStart) {
  // A drive at 10 m/s recorded as the scanner turns: without deskewing, points are up to ~1 m off;
  // the importer's per-point times (azimuth over timestamps_start..end) and the reader's motion
  // (FrameMotion: the OXTS speed and yaw rate) put them back, and the mid-sweep OXTS fix is moved
  // to the sweep start the frame timestamp now is.
  testing::TempDir tmp;
  const auto sk = testing::MakeSkewedKittiRaw(tmp.path(), 4);
  KittiImportOptions o;
  o.velodyne_dir = sk.k.velodyne_dir;
  o.oxts_dir = sk.k.oxts_dir;
  o.log = Fast();
  auto r = ImportKitti(o, tmp.path() + "/raw.hdlog");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->point_times, "azimuth");
  const LogContents log = ReadLog(tmp.path() + "/raw.hdlog");
  ASSERT_EQ(log.frames.size(), 4u);
  // The sweeps last 99.5-100.5 ms: the median of mid-sweep − start is 50 ms (to the ns rounding).
  EXPECT_NEAR(static_cast<double>(log.header.lidar_gnss_time_offset_ns()), 50e6, 0.3e6);
  const storage::SensorRig rig = storage::SensorRig::FromHeader(log.header);
  auto proj = core::MapProjector::Create(testing::FixtureWorld());
  ASSERT_TRUE(proj.ok());
  core::VehicleMotion motion;
  storage::LidarScan scratch;
  for (size_t i = 0; i < 4; ++i) {
    const auto& f = log.frames[i];
    EXPECT_EQ(f.timestamp_ns(), sk.start_ns[i]);
    motion = storage::FrameMotion(f, i + 1 < 4 ? &log.frames[i + 1] : nullptr, motion);
    ASSERT_TRUE(motion.valid);
    auto fixed = storage::GnssInsPose(f, *proj, rig, motion);
    auto as_is = storage::GnssInsPose(f, *proj, rig);
    ASSERT_TRUE(fixed.ok() && as_is.ok());
    const core::Pose& truth = sk.T_world_vehicle_at_start[i];
    EXPECT_LT(testing::TransErr(*fixed, truth), 0.01) << i;
    EXPECT_GT(testing::TransErr(*as_is, truth), 0.4) << i;  // half a sweep at 10 m/s
    double max_err[2] = {0, 0};
    for (const bool deskew : {true, false}) {
      storage::FramePointOptions po;
      po.deskew = deskew;
      core::Points pts;
      auto st = storage::FramePoints(f, rig, po, motion, &pts, &scratch);
      ASSERT_TRUE(st.ok()) << st.status().ToString();
      ASSERT_EQ(pts.size(), sk.world[i].size());
      EXPECT_EQ(st->deskewed, deskew);
      for (size_t j = 0; j < pts.size(); ++j) {
        max_err[deskew ? 0 : 1] = std::max(max_err[deskew ? 0 : 1], (truth * pts[j] - sk.world[i][j]).norm());
      }
    }
    EXPECT_LT(max_err[0], 0.02) << i;
    EXPECT_GT(max_err[1], 0.8) << i;
    if (i == 0)
      std::printf("[deskew] frame 0: max point error %.4f m deskewed, %.3f m as recorded\n", max_err[0], max_err[1]);
  }
}

TEST(KittiOdometryImport, PosesComeOutInTheFirstVelodyneFrame) {
  testing::TempDir tmp;
  const auto k = testing::MakeKittiOdometry(tmp.path(), 5);
  KittiImportOptions o;
  o.velodyne_dir = k.velodyne_dir;
  o.poses_file = k.poses_file;
  o.log = Fast();
  o.log.log_id = "seq07";
  auto r = ImportKitti(o, tmp.path() + "/odo.hdlog");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->layout, "kitti-odometry");
  EXPECT_EQ(r->local_frame, "kitti_odometry_velo0");
  const LogContents log = ReadLog(tmp.path() + "/odo.hdlog");
  EXPECT_EQ(log.header.log_id(), "seq07");
  ASSERT_EQ(log.frames.size(), 5u);
  EXPECT_LT(testing::TransErr(PoseOf(log.header.sensors(0).t_vehicle_sensor()), core::Pose::Identity()), 1e-15);
  for (size_t i = 0; i < 5; ++i) {
    const auto& f = log.frames[i];
    ASSERT_TRUE(f.has_t_local_vehicle());
    EXPECT_LT(testing::TransErr(PoseOf(f.t_local_vehicle()), k.T_velo0_velo[i]), 1e-9) << i;
    EXPECT_LT(testing::RotErrDeg(PoseOf(f.t_local_vehicle()), k.T_velo0_velo[i]), 1e-7) << i;
    // times.txt: seconds since the start, added to the start time.
    EXPECT_EQ(f.timestamp_ns(), kDefaultImportStartTimeNs + static_cast<int64_t>(std::llround(0.1036e9 * double(i))));
    ExpectScan(f, k.scans[i], true);
  }
}

TEST(KittiImport, BadInputIsReportedAndLeavesNoLog) {
  testing::TempDir tmp;
  const auto raw = testing::MakeKittiRaw(tmp.path() + "/r", 3);
  const auto odo = testing::MakeKittiOdometry(tmp.path() + "/o", 3);
  const std::string out = tmp.path() + "/out.hdlog";
  auto run = [&](KittiImportOptions o) {
    o.log = Fast();
    return ImportKitti(o, out).status();
  };
  KittiImportOptions ro;
  ro.velodyne_dir = raw.velodyne_dir;
  ro.oxts_dir = raw.oxts_dir;
  KittiImportOptions oo;
  oo.velodyne_dir = odo.velodyne_dir;
  oo.poses_file = odo.poses_file;

  // Both layouts, or neither.
  KittiImportOptions both = ro;
  both.poses_file = odo.poses_file;
  EXPECT_EQ(run(both).code(), StatusCode::kInvalidArgument);
  KittiImportOptions neither = ro;
  neither.oxts_dir.clear();
  EXPECT_EQ(run(neither).code(), StatusCode::kInvalidArgument);
  // Missing folders and files.
  KittiImportOptions missing = ro;
  missing.velodyne_dir = tmp.path() + "/nowhere";
  EXPECT_EQ(run(missing).code(), StatusCode::kNotFound);
  fs::rename(raw.date_dir + "/calib_imu_to_velo.txt", tmp.path() + "/calib_imu_to_velo.txt");
  Status s = run(ro);
  EXPECT_EQ(s.code(), StatusCode::kNotFound);
  EXPECT_NE(s.message().find("calib_imu_to_velo.txt"), std::string::npos) << s.ToString();
  KittiImportOptions with_calib = ro;
  with_calib.calib_file = tmp.path() + "/calib_imu_to_velo.txt";
  EXPECT_TRUE(run(with_calib).ok());
  fs::remove(out);
  // A malformed OXTS record (29 values) in the middle: the error names it, and no log appears.
  const std::string rec = raw.oxts_dir + "/data/" + testing::Frame10(1) + ".txt";
  const std::string good = testing::ReadFileText(rec);
  testing::WriteText(rec, good.substr(0, good.rfind(' ')) + "\n");
  s = run(with_calib);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find(testing::Frame10(1) + ".txt: expected 30 OXTS values, found 29"), std::string::npos)
      << s.ToString();
  EXPECT_FALSE(fs::exists(out));
  testing::WriteText(rec, good);
  // Mismatched counts: one OXTS record too few.
  fs::remove(raw.oxts_dir + "/data/" + testing::Frame10(2) + ".txt");
  s = run(with_calib);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("3 scans"), std::string::npos) << s.ToString();
  EXPECT_NE(s.message().find("2 OXTS records"), std::string::npos) << s.ToString();
  // Odometry: a malformed pose line, a missing pose, a timestamps file of the wrong length.
  const std::string poses = testing::ReadFileText(odo.poses_file);
  testing::WriteText(odo.poses_file, poses.substr(0, poses.find('\n')) + "\n1 0 0\n" +
                                         poses.substr(poses.find('\n', poses.find('\n') + 1) + 1));
  s = run(oo);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("07.txt:2: expected 12 numbers"), std::string::npos) << s.ToString();
  testing::WriteText(odo.poses_file, poses.substr(0, poses.rfind('\n', poses.size() - 2) + 1));
  s = run(oo);
  EXPECT_NE(s.message().find("3 scans"), std::string::npos) << s.ToString();
  testing::WriteText(odo.poses_file, poses);
  testing::WriteText(odo.seq_dir + "/times.txt", "0.0\n0.1\n");
  s = run(oo);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("but 2 timestamps"), std::string::npos) << s.ToString();
  testing::WriteText(odo.seq_dir + "/times.txt", "0.0\n0.1\nlater\n");
  s = run(oo);
  EXPECT_NE(s.message().find("times.txt:3: not a timestamp"), std::string::npos) << s.ToString();
  fs::remove(odo.seq_dir + "/times.txt");
  // A scan whose size is not a multiple of 16 bytes.
  testing::WriteText(odo.velodyne_dir + "/000001.bin", std::string(40, '\0'));
  s = run(oo);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("000001.bin: size 40 is not a multiple of the 16-byte record"), std::string::npos)
      << s.ToString();
  EXPECT_FALSE(fs::exists(out));
  // An existing log is not replaced without overwrite.
  testing::WriteBin(odo.velodyne_dir + "/000001.bin", odo.scans[1]);
  ASSERT_TRUE(run(oo).ok());
  EXPECT_EQ(run(oo).code(), StatusCode::kAlreadyExists);
}

TEST(KittiTimestamps, DatesAndSeconds) {
  bool abs = false;
  auto t = ParseKittiTimestamp("2011-09-26 13:02:25.964389445", &abs);
  ASSERT_TRUE(t.ok());
  EXPECT_TRUE(abs);
  EXPECT_EQ(*t, 1317042145964389445LL);
  t = ParseKittiTimestamp("2011-09-26 13:02:25.5", &abs);
  ASSERT_TRUE(t.ok());
  EXPECT_EQ(*t, 1317042145500000000LL);
  t = ParseKittiTimestamp("1.036000e-01", &abs);
  ASSERT_TRUE(t.ok());
  EXPECT_FALSE(abs);
  EXPECT_EQ(*t, 103600000);
  EXPECT_FALSE(ParseKittiTimestamp("2011-13-26 13:02:25", &abs).ok());
  EXPECT_FALSE(ParseKittiTimestamp("2011-09-26 13:02:25.5x", &abs).ok());
  EXPECT_FALSE(ParseKittiTimestamp("soon", &abs).ok());
}

TEST(SequenceImport, PcdWithCsvPoses) {
  testing::TempDir tmp;
  const std::string clouds = tmp.path() + "/clouds";
  testing::Mkdir(clouds);
  const auto poses = testing::DrivePoses(4);
  std::string csv = "timestamp,x,y,z,roll,pitch,yaw\n";
  const core::Pose T_vs = core::PoseFromXyzRpy(1.2, 0, 1.8, 0, 0.02, 0.01);
  std::vector<core::Points> scans;
  for (int i = 0; i < 4; ++i) {
    const core::Pose T_ws = poses[i] * T_vs;
    scans.push_back(testing::ScanFrom(T_ws, 300 + i));
    // Unpadded numbers: natural order puts 2 before 10.
    ASSERT_TRUE(WritePcd(clouds + "/scan_" + std::to_string(i == 3 ? 10 : i) + ".pcd", scans.back()).ok());
    const core::Vec3 rpy = testing::RpyOf(T_ws.linear());
    char line[256];
    std::snprintf(line, sizeof(line), "%.9f,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", 1317024145.0 + 0.1 * i,
                  T_ws.translation().x(), T_ws.translation().y(), T_ws.translation().z(), rpy.x(), rpy.y(), rpy.z());
    csv += line;
  }
  testing::WriteText(tmp.path() + "/poses.csv", csv);
  SequenceImportOptions o;
  o.clouds_dir = clouds;
  o.poses_file = tmp.path() + "/poses.csv";
  o.format = PoseFormat::kCsv;
  o.T_vehicle_sensor = T_vs;
  o.log = Fast();
  auto r = ImportSequence(o, tmp.path() + "/seq.hdlog");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->local_frame, "sequence:poses.csv");
  const LogContents log = ReadLog(tmp.path() + "/seq.hdlog");
  ASSERT_EQ(log.frames.size(), 4u);
  EXPECT_LT(testing::TransErr(PoseOf(log.header.sensors(0).t_vehicle_sensor()), T_vs), 1e-12);
  for (size_t i = 0; i < 4; ++i) {
    const auto& f = log.frames[i];
    // Absolute times are kept (to the double precision of seconds in the CSV, ~0.2 µs here).
    EXPECT_NEAR(static_cast<double>(f.timestamp_ns() - (1317024145000000000LL + static_cast<int64_t>(i) * 100000000LL)),
                0.0, 1000.0);
    // Poses were of the sensor: the log holds T_local_vehicle = T_local_sensor · T_vehicle_sensor⁻¹.
    EXPECT_LT(testing::TransErr(PoseOf(f.t_local_vehicle()), poses[i]), 1e-9);
    EXPECT_LT(testing::RotErrDeg(PoseOf(f.t_local_vehicle()), poses[i]), 1e-7);
    ExpectScan(f, scans[i], false);
  }
}

// A pose with a timestamp, as a TUM file holds it.
StampedPose Stamped(int64_t t_ns, const core::Pose& T) {
  StampedPose p;
  p.has_time = true;
  p.t_ns = t_ns;
  p.T = T;
  return p;
}

// Writes `poses` to root/poses.tum; the options to import the clouds of `clouds` with them.
SequenceImportOptions TumSequence(const std::string& root, const std::string& clouds,
                                  const std::vector<StampedPose>& poses) {
  EXPECT_TRUE(WriteTumPoses(root + "/poses.tum", poses).ok());
  SequenceImportOptions o;
  o.clouds_dir = clouds;
  o.poses_file = root + "/poses.tum";
  o.log = Fast();
  return o;
}

// An ASCII PCD with x y z intensity, a time field and a ring field.
void WriteTimedPcd(const std::string& path, const core::Points& pts, const std::string& time_name,
                   const std::string& time_type, const std::vector<double>& times, const std::vector<int>& rings,
                   bool float_ring = false) {
  std::string text = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity " + time_name + " ring\nSIZE 4 4 4 4 " +
                     (time_type == "F8" ? "8" : "4") + (float_ring ? " 4" : " 2") + "\nTYPE F F F F " +
                     time_type.substr(0, 1) + (float_ring ? " F" : " U") + "\nCOUNT 1 1 1 1 1 1\nWIDTH " +
                     std::to_string(pts.size()) + "\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " +
                     std::to_string(pts.size()) + "\nDATA ascii\n";
  for (size_t i = 0; i < pts.size(); ++i) {
    char line[256];
    std::snprintf(line, sizeof(line), "%.6f %.6f %.6f %.2f %.17g %d\n", pts[i].x(), pts[i].y(), pts[i].z(),
                  static_cast<double>(i % 100) / 100.0, times[i], rings[i]);
    text += line;
  }
  testing::WriteText(path, text);
}

TEST(SequenceImport, PcdTimeIntensityAndRingFieldsAreKept) {
  // A Velodyne-driver cloud (float `time` in s, relative to its stamp, negative first) and an
  // Ouster-driver one (uint32 `t` in ns): offsets from the earliest point, in seconds; intensity
  // and ring carried through.
  for (const bool ouster : {false, true}) {
    testing::TempDir tmp;
    const std::string clouds = tmp.path() + "/clouds";
    testing::Mkdir(clouds);
    const auto poses = testing::DrivePoses(2);
    std::vector<StampedPose> tum;
    std::vector<core::Points> scans;
    std::vector<std::vector<double>> offsets;
    std::vector<std::vector<int>> rings;
    for (int i = 0; i < 2; ++i) {
      scans.push_back(testing::ScanFrom(poses[i], 500 + i));
      const size_t n = scans.back().size();
      std::vector<double> t(n), off(n);
      std::vector<int> ring(n);
      for (size_t j = 0; j < n; ++j) {
        off[j] = 0.1 * static_cast<double>(j) / static_cast<double>(n);
        t[j] = ouster ? std::round(off[j] * 1e9) + 1000 : off[j] - 0.05;
        ring[j] = static_cast<int>(j % 64);
      }
      WriteTimedPcd(clouds + "/" + std::to_string(i) + ".pcd", scans.back(), ouster ? "t" : "time",
                    ouster ? "U4" : "F4", t, ring);
      offsets.push_back(off);
      rings.push_back(ring);
      tum.push_back(Stamped(100000000LL * i, poses[i]));
    }
    SequenceImportOptions o = TumSequence(tmp.path(), clouds, tum);
    auto r = ImportSequence(o, tmp.path() + "/seq.hdlog");
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->point_times, "field");
    EXPECT_TRUE(r->intensity);
    EXPECT_TRUE(r->rings);
    const LogContents log = ReadLog(tmp.path() + "/seq.hdlog");
    ASSERT_EQ(log.frames.size(), 2u);
    for (size_t i = 0; i < 2; ++i) {
      auto scan = storage::UnpackLidarScan(log.frames[i].points());
      ASSERT_TRUE(scan.ok());
      ASSERT_EQ(scan->size(), scans[i].size());
      ASSERT_EQ(scan->time_offset.size(), scans[i].size());
      ASSERT_EQ(scan->ring.size(), scans[i].size());
      for (size_t j = 0; j < scan->size(); j += 37) {
        EXPECT_NEAR(scan->time_offset[j], offsets[i][j], 2e-6) << ouster << " " << j;  // float32 `time`
        EXPECT_EQ(scan->ring[j], rings[i][j]);
        EXPECT_FLOAT_EQ(scan->intensity[j], static_cast<float>(j % 100) / 100.0f);
      }
    }
    // Told there are no per-point times, it writes none.
    o.log.point_times = PointTimes::kNone;
    o.log.overwrite = true;
    r = ImportSequence(o, tmp.path() + "/seq.hdlog");
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->point_times, "none");
    EXPECT_TRUE(ReadLog(tmp.path() + "/seq.hdlog").frames[0].points().time_offsets().empty());
  }
}

TEST(SequenceImport, ARingOutOfRangeIsDataLossAndLeavesNoLog) {
  testing::TempDir tmp;
  const std::string clouds = tmp.path() + "/clouds";
  testing::Mkdir(clouds);
  const core::Points pts = {{1, 2, 3}, {4, 5, 6}};
  WriteTimedPcd(clouds + "/0.pcd", pts, "time", "F4", {0.0, 0.01}, {3, 70000}, /*float_ring=*/true);
  const SequenceImportOptions o = TumSequence(tmp.path(), clouds, {Stamped(0, core::Pose::Identity())});
  auto r = ImportSequence(o, tmp.path() + "/seq.hdlog");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("ring 70000"), std::string::npos) << r.status().message();
  EXPECT_FALSE(fs::exists(tmp.path() + "/seq.hdlog"));
}

TEST(AzimuthTimeOffsets, AClockwiseSweepFromBehind) {
  // Facing backward at the start, left at a quarter, forward at half, right at three quarters.
  const std::vector<Eigen::Vector3f> xyz = {{-5, 1e-6f, 0}, {0, 5, 1}, {5, 0, -1}, {0, -5, 0}, {-5, -1e-4f, 0}};
  const auto t = AzimuthTimeOffsets(xyz, 0.1);
  ASSERT_EQ(t.size(), 5u);
  EXPECT_NEAR(t[0], 0.0, 1e-6);
  EXPECT_NEAR(t[1], 0.025, 1e-6);
  EXPECT_NEAR(t[2], 0.05, 1e-6);
  EXPECT_NEAR(t[3], 0.075, 1e-6);
  EXPECT_NEAR(t[4], 0.1, 1e-4);
  EXPECT_LT(t[4], 0.1f);
}

TEST(SequenceImport, BinWithTumPosesAndRelativeTimes) {
  testing::TempDir tmp;
  const std::string clouds = tmp.path() + "/clouds";
  testing::Mkdir(clouds);
  const auto poses = testing::DrivePoses(3);
  std::vector<StampedPose> tum;
  std::vector<core::Points> scans;
  for (int i = 0; i < 3; ++i) {
    scans.push_back(testing::ScanFrom(poses[i], 400 + i));
    testing::WriteBin(clouds + "/" + std::to_string(i) + ".bin", scans.back(), /*with_intensity=*/false);
    tum.push_back(Stamped(250000000LL * i, poses[i]));
  }
  SequenceImportOptions o = TumSequence(tmp.path(), clouds, tum);
  o.bin_fields = BinFields::kXyz;
  o.poses_are_sensor = false;
  o.local_frame = "slam_map";
  o.log.start_time_ns = testing::kFixtureT0;
  auto r = ImportSequence(o, tmp.path() + "/seq.hdlog");
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const LogContents log = ReadLog(tmp.path() + "/seq.hdlog");
  EXPECT_EQ(log.header.local_frame(), "slam_map");
  ASSERT_EQ(log.frames.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(log.frames[i].timestamp_ns(), testing::kFixtureT0 + static_cast<int64_t>(i) * 250000000LL);
    EXPECT_LT(testing::TransErr(PoseOf(log.frames[i].t_local_vehicle()), poses[i]), 1e-9);
    ExpectScan(log.frames[i], scans[i], false);
  }
}

TEST(SequenceImport, BadInput) {
  testing::TempDir tmp;
  const std::string clouds = tmp.path() + "/clouds";
  testing::Mkdir(clouds);
  const auto poses = testing::DrivePoses(3);
  std::vector<StampedPose> tum;
  for (int i = 0; i < 3; ++i) {
    testing::WriteBin(clouds + "/" + std::to_string(i) + ".bin", testing::ScanFrom(poses[i], 500 + i));
    StampedPose p;
    p.has_time = true;
    p.t_ns = 100000000LL * i;
    p.T = poses[i];
    tum.push_back(p);
  }
  ASSERT_TRUE(WriteTumPoses(tmp.path() + "/poses.tum", tum).ok());
  tum.pop_back();
  ASSERT_TRUE(WriteTumPoses(tmp.path() + "/short.tum", tum).ok());
  const std::string out = tmp.path() + "/seq.hdlog";
  SequenceImportOptions o;
  o.clouds_dir = clouds;
  o.poses_file = tmp.path() + "/poses.tum";
  o.log = Fast();
  auto run = [&](const SequenceImportOptions& x) { return ImportSequence(x, out).status(); };
  ASSERT_TRUE(run(o).ok());
  fs::remove(out);
  SequenceImportOptions s = o;
  s.poses_file = tmp.path() + "/short.tum";
  Status st = run(s);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("3 clouds"), std::string::npos) << st.ToString();
  EXPECT_NE(st.message().find("2 poses"), std::string::npos) << st.ToString();
  s = o;
  s.poses_file = tmp.path() + "/none.tum";
  EXPECT_EQ(run(s).code(), StatusCode::kNotFound);
  s = o;
  s.format = PoseFormat::kCsv;  // a TUM file read as CSV: no x column in its "header"
  EXPECT_EQ(run(s).code(), StatusCode::kInvalidArgument);
  s = o;
  s.clouds_dir = tmp.path();  // no clouds there
  EXPECT_EQ(run(s).code(), StatusCode::kNotFound);
  // A cloud of NaNs only.
  const std::vector<float> nans(8, NAN);
  testing::WriteText(clouds + "/1.bin", std::string(reinterpret_cast<const char*>(nans.data()), 32));
  st = run(o);
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("1.bin: no finite points"), std::string::npos) << st.ToString();
  // A corrupt PCD.
  fs::remove(clouds + "/1.bin");
  testing::WriteText(clouds + "/1.pcd", "not a pcd\n");
  st = run(o);
  EXPECT_EQ(st.code(), StatusCode::kDataLoss);
  EXPECT_NE(st.message().find("1.pcd"), std::string::npos) << st.ToString();
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace hdmap::tools
