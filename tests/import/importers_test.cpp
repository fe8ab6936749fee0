// Drive-log importers (tools/import importers.hpp) on fixtures the tests write: KITTI raw and
// odometry layouts, PCD and .bin sequences with CSV and TUM poses, and bad input.
#include <gtest/gtest.h>

#include <filesystem>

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
  for (size_t i = 0; i < 3; ++i) EXPECT_EQ(log.frames[i].timestamp_ns(), testing::kFixtureT0 + int64_t(i) * 100000000);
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
    StampedPose p;
    p.has_time = true;
    p.t_ns = 250000000LL * i;
    p.T = poses[i];
    tum.push_back(p);
  }
  ASSERT_TRUE(WriteTumPoses(tmp.path() + "/poses.tum", tum).ok());
  SequenceImportOptions o;
  o.clouds_dir = clouds;
  o.poses_file = tmp.path() + "/poses.tum";
  o.bin_fields = BinFields::kXyz;
  o.poses_are_sensor = false;
  o.local_frame = "slam_map";
  o.log = Fast();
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
