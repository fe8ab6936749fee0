// ValidateHeader / ValidateFrame / DriveLogValidator: each defect is INVALID_ARGUMENT naming its field.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <limits>

#include "hdmap/storage/log/log_validation.hpp"
#include "storage/log_test_util.hpp"

namespace hdmap::storage {
namespace {

using hdmap::testing::MakeFrame;
using hdmap::testing::MakeHeader;
using hdmap::testing::SetIdentity;
using hdmap::v1::DriveLogFrame;
using hdmap::v1::DriveLogHeader;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

void SetPointValue(DriveLogFrame* f, size_t point, int component, float v) {
  std::string* x = f->mutable_points()->mutable_xyzi();
  std::memcpy(x->data() + point * 16 + component * 4, &v, 4);
}

void SetTimeOffset(DriveLogFrame* f, size_t point, float v) {
  std::string* t = f->mutable_points()->mutable_time_offsets();
  std::memcpy(t->data() + point * 4, &v, 4);
}

struct FrameCase {
  const char* name;
  std::function<void(DriveLogFrame*)> mutate;
  const char* expected;  // substring of the message
};

TEST(LogValidation, ValidFramesPass) {
  for (uint64_t i = 0; i < 8; ++i) {  // full and reduced frames (see MakeFrame)
    const Status s = ValidateFrame(MakeFrame(i, 100), FrameLimits{});
    EXPECT_TRUE(s.ok()) << s.ToString();
  }
  DriveLogFrame no_optional = MakeFrame(0, 10);
  no_optional.clear_gnss();
  no_optional.clear_ins();
  no_optional.clear_odometry();
  no_optional.clear_t_local_vehicle();
  EXPECT_TRUE(ValidateFrame(no_optional, FrameLimits{}).ok());
}

TEST(LogValidation, EachFrameDefectIsNamed) {
  const std::vector<FrameCase> cases = {
      {"nan latitude", [](DriveLogFrame* f) { f->mutable_gnss()->set_latitude_deg(kNaN); }, "gnss.latitude_deg is nan"},
      {"inf longitude", [](DriveLogFrame* f) { f->mutable_gnss()->set_longitude_deg(-kInf); },
       "gnss.longitude_deg is -inf"},
      {"latitude > 90", [](DriveLogFrame* f) { f->mutable_gnss()->set_latitude_deg(90.5); },
       "gnss.latitude_deg is 90.5 deg, outside [-90, 90]"},
      {"longitude < -180", [](DriveLogFrame* f) { f->mutable_gnss()->set_longitude_deg(-181); },
       "gnss.longitude_deg is -181 deg"},
      {"height", [](DriveLogFrame* f) { f->mutable_gnss()->set_height_m(4e5); }, "gnss.height_m is 400000 m"},
      {"nan height", [](DriveLogFrame* f) { f->mutable_gnss()->set_height_m(kNaN); }, "gnss.height_m is nan"},
      {"covariance size", [](DriveLogFrame* f) { f->mutable_gnss()->mutable_position_covariance()->RemoveLast(); },
       "position_covariance has 8 entries"},
      {"covariance nan", [](DriveLogFrame* f) { f->mutable_gnss()->set_position_covariance(4, kNaN); },
       "position_covariance entry 4 is nan"},
      {"covariance asymmetric", [](DriveLogFrame* f) { f->mutable_gnss()->set_position_covariance(1, 0.5); },
       "position_covariance is not symmetric"},
      {"covariance negative variance", [](DriveLogFrame* f) { f->mutable_gnss()->set_position_covariance(8, -1); },
       "position_covariance diagonal entry 2 is negative"},
      {"fix type", [](DriveLogFrame* f) { f->mutable_gnss()->set_fix_type(static_cast<hdmap::v1::GnssFixType>(42)); },
       "gnss.fix_type is 42"},
      {"quaternion norm", [](DriveLogFrame* f) { f->mutable_ins()->set_qw(2.0); }, "ins quaternion has norm"},
      {"quaternion nan", [](DriveLogFrame* f) { f->mutable_ins()->set_qx(kNaN); }, "ins quaternion has a non-finite"},
      {"ins covariance", [](DriveLogFrame* f) { f->mutable_ins()->add_orientation_covariance(0); },
       "orientation_covariance has 10 entries"},
      {"odometry speed", [](DriveLogFrame* f) { f->mutable_odometry()->set_speed_mps(kNaN); },
       "odometry.speed_mps is nan"},
      {"odometry yaw rate", [](DriveLogFrame* f) { f->mutable_odometry()->set_yaw_rate_rps(50); },
       "odometry.yaw_rate_rps is 50 rad/s"},
      {"timestamp 0", [](DriveLogFrame* f) { f->set_timestamp_ns(0); }, "timestamp_ns is 0 ns, outside"},
      {"timestamp in 2200", [](DriveLogFrame* f) { f->set_timestamp_ns(7258118400LL * 1000000000LL); },
       "timestamp_ns is 7258118400000000000 ns"},
      {"empty sensor id", [](DriveLogFrame* f) { f->clear_sensor_id(); }, "DriveLogFrame.sensor_id is empty"},
      {"pose scale", [](DriveLogFrame* f) { f->mutable_t_local_vehicle()->set_m(0, 2.0); },
       "T_local_vehicle rotation is not orthonormal"},
      {"pose size", [](DriveLogFrame* f) { f->mutable_t_local_vehicle()->mutable_m()->RemoveLast(); },
       "T_local_vehicle has 15 values"},
      {"pose last row", [](DriveLogFrame* f) { f->mutable_t_local_vehicle()->set_m(13, 1.0); },
       "T_local_vehicle last row is not 0 0 0 1"},
      {"pose nan", [](DriveLogFrame* f) { f->mutable_t_local_vehicle()->set_m(3, kNaN); },
       "T_local_vehicle value 3 is nan"},
      {"no points", [](DriveLogFrame* f) { f->clear_points(); }, "points has 0 points (min 1)"},
      {"xyzi not a multiple of 16", [](DriveLogFrame* f) { f->mutable_points()->mutable_xyzi()->push_back('x'); },
       "xyzi has 1601 bytes, not a multiple of 16"},
      {"labels count", [](DriveLogFrame* f) { f->mutable_points()->mutable_labels()->pop_back(); },
       "labels has 99 bytes for 100 points"},
      {"nan point", [](DriveLogFrame* f) { SetPointValue(f, 7, 1, std::nanf("")); }, "point 7 is not finite"},
      {"inf intensity", [](DriveLogFrame* f) { SetPointValue(f, 9, 3, INFINITY); }, "point 9 is not finite"},
      {"far point", [](DriveLogFrame* f) { SetPointValue(f, 3, 0, 5000.0f); }, "point 3 is 5000"},
      {"negative time offset", [](DriveLogFrame* f) { SetTimeOffset(f, 5, -0.01f); },
       "time_offsets entry 5 is -0.00999999978 s"},
      {"nan time offset", [](DriveLogFrame* f) { SetTimeOffset(f, 6, std::nanf("")); }, "time_offsets entry 6 is nan"},
      {"time offset too large", [](DriveLogFrame* f) { SetTimeOffset(f, 0, 2.0f); }, "time_offsets entry 0 is 2 s"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    DriveLogFrame f = MakeFrame(0, 100);
    ASSERT_TRUE(ValidateFrame(f, FrameLimits{}).ok());
    c.mutate(&f);
    const Status s = ValidateFrame(f, FrameLimits{});
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.ToString();
    EXPECT_NE(s.message().find(c.expected), std::string::npos) << s.message();
  }
}

TEST(LogValidation, LimitsAreConfigurable) {
  DriveLogFrame f = MakeFrame(0, 100);
  FrameLimits l;
  l.max_points = 50;
  Status s = ValidateFrame(f, l);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("points has 100 points (max 50)"), std::string::npos) << s.message();
  l = FrameLimits{};
  l.min_points = 0;
  f.clear_points();
  EXPECT_TRUE(ValidateFrame(f, l).ok());  // GNSS-only frames when allowed

  f = MakeFrame(0, 100);
  SetPointValue(&f, 2, 2, std::nanf(""));
  l = FrameLimits{};
  l.check_point_values = false;  // sizes only
  EXPECT_TRUE(ValidateFrame(f, l).ok());
  l.min_timestamp_ns = 0;
  f.set_timestamp_ns(1000);
  EXPECT_TRUE(ValidateFrame(f, l).ok());
}

TEST(LogValidation, HeaderDefectsAreNamed) {
  EXPECT_TRUE(ValidateHeader(MakeHeader(), FrameLimits{}).ok());
  DriveLogHeader no_gnss = MakeHeader();
  no_gnss.clear_t_vehicle_gnss();  // optional: identity
  EXPECT_TRUE(ValidateHeader(no_gnss, FrameLimits{}).ok());

  const std::vector<std::pair<std::function<void(DriveLogHeader*)>, const char*>> cases = {
      {[](DriveLogHeader* h) { h->set_format_version(0); }, "format_version is 0"},
      {[](DriveLogHeader* h) { h->clear_log_id(); }, "log_id is empty"},
      {[](DriveLogHeader* h) { h->set_vehicle_id(std::string(300, 'v')); }, "vehicle_id has 300 bytes (max 256)"},
      {[](DriveLogHeader* h) { h->set_start_time_ns(-5); }, "start_time_ns is -5 ns"},
      {[](DriveLogHeader* h) { h->clear_sensors(); }, "sensors is empty"},
      {[](DriveLogHeader* h) { h->mutable_sensors(1)->set_id("lidar_top"); },
       "sensors[1].id 'lidar_top' is not unique"},
      {[](DriveLogHeader* h) { h->mutable_sensors(0)->clear_id(); }, "sensors[0].id is empty"},
      {[](DriveLogHeader* h) { h->mutable_sensors(0)->clear_t_vehicle_sensor(); },
       "sensors[0].T_vehicle_sensor has 0 values"},
      {[](DriveLogHeader* h) {  // a reflection: orthonormal but det -1
         h->mutable_sensors(1)->mutable_t_vehicle_sensor()->set_m(10, -1.0);
       },
       "sensors[1].T_vehicle_sensor rotation has determinant -1"},
      {[](DriveLogHeader* h) { h->mutable_sensors(0)->set_rate_hz(kNaN); }, "sensors[0].rate_hz is nan"},
      {[](DriveLogHeader* h) { SetIdentity(h->mutable_t_vehicle_gnss(), 2e7, 0, 0); },
       "T_vehicle_gnss translation is 20000000 m"},
      {[](DriveLogHeader* h) { h->set_lidar_gnss_time_offset_ns(60LL * 1000000000LL); },
       "lidar_gnss_time_offset_ns is 60000000000 ns"},
  };
  for (const auto& [mutate, expected] : cases) {
    SCOPED_TRACE(expected);
    DriveLogHeader h = MakeHeader();
    mutate(&h);
    const Status s = ValidateHeader(h, FrameLimits{});
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.ToString();
    EXPECT_NE(s.message().find(expected), std::string::npos) << s.message();
  }
}

TEST(LogValidation, SequenceChecksIndexSensorsAndTime) {
  DriveLogValidator v;
  EXPECT_EQ(v.CheckFrame(MakeFrame(0, 10)).code(), StatusCode::kInvalidArgument);  // before the header
  EXPECT_EQ(v.CheckEnd(0).code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(v.CheckHeader(MakeHeader()).ok());
  for (uint64_t i = 0; i < 6; ++i) {
    const Status s = v.CheckFrame(MakeFrame(i, 10));  // two sensors, interleaved
    ASSERT_TRUE(s.ok()) << s.ToString();
  }
  EXPECT_EQ(v.frames_checked(), 6u);

  Status s = v.CheckFrame(MakeFrame(7, 10));
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("frame 6: DriveLogFrame.index is 7 (expected 6)"), std::string::npos) << s.message();

  DriveLogFrame unknown = MakeFrame(6, 10);
  unknown.set_sensor_id("camera");
  s = v.CheckFrame(unknown);
  EXPECT_NE(s.message().find("sensor_id 'camera' is not declared"), std::string::npos) << s.message();

  DriveLogFrame back = MakeFrame(6, 10);  // sensor lidar_top, whose last frame was index 4
  back.set_timestamp_ns(MakeFrame(4, 10).timestamp_ns() - 1);
  s = v.CheckFrame(back);
  EXPECT_NE(s.message().find("is before the previous frame of sensor 'lidar_top'"), std::string::npos) << s.message();

  DriveLogFrame nan = MakeFrame(6, 10);
  nan.mutable_gnss()->set_latitude_deg(kNaN);
  s = v.CheckFrame(nan);
  EXPECT_NE(s.message().find("frame 6: DriveLogFrame.gnss.latitude_deg is nan"), std::string::npos) << s.message();

  EXPECT_TRUE(v.CheckFrame(MakeFrame(6, 10)).ok());
  s = v.CheckHeader(MakeHeader());
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("a second header"), std::string::npos) << s.message();

  s = v.CheckEnd(6);
  EXPECT_NE(s.message().find("counts 6 frames, the log has 7"), std::string::npos) << s.message();
  EXPECT_FALSE(v.end_seen());
  ASSERT_TRUE(v.CheckEnd(7).ok());
  EXPECT_TRUE(v.end_seen());
  s = v.CheckFrame(MakeFrame(7, 10));
  EXPECT_NE(s.message().find("after the end of the log"), std::string::npos) << s.message();
  EXPECT_EQ(v.CheckEnd(7).code(), StatusCode::kInvalidArgument);
}

TEST(LogValidation, TheSavedStateResumesTheSequenceRules) {
  DriveLogValidator v;
  ASSERT_TRUE(v.CheckHeader(MakeHeader()).ok());
  for (uint64_t i = 0; i < 5; ++i) ASSERT_TRUE(v.CheckFrame(MakeFrame(i, 10)).ok());
  const std::string saved = v.SaveState();

  DriveLogValidator r;
  ASSERT_TRUE(r.RestoreState(saved).ok());
  EXPECT_TRUE(r.header_seen());
  EXPECT_EQ(r.frames_checked(), 5u);
  // The rules go on where they stopped: the next index, the sensors declared, their last times.
  EXPECT_NE(r.CheckFrame(MakeFrame(6, 10)).message().find("index is 6 (expected 5)"), std::string::npos);
  DriveLogFrame back = MakeFrame(5, 10);  // before the last frame of its sensor
  uint64_t last_of_sensor = 4;
  while (MakeFrame(last_of_sensor, 10).sensor_id() != back.sensor_id()) --last_of_sensor;
  back.set_timestamp_ns(MakeFrame(last_of_sensor, 10).timestamp_ns() - 1);
  EXPECT_NE(r.CheckFrame(back).message().find("is before the previous frame"), std::string::npos);
  DriveLogFrame unknown = MakeFrame(5, 10);
  unknown.set_sensor_id("camera");
  EXPECT_NE(r.CheckFrame(unknown).message().find("not declared"), std::string::npos);
  ASSERT_TRUE(r.CheckFrame(MakeFrame(5, 10)).ok());
  EXPECT_EQ(r.CheckHeader(MakeHeader()).code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(r.CheckEnd(6).ok());

  // Bytes that are not a saved state leave the validator as it was.
  for (const std::string bad :
       {"", "{not json", "[]", R"({"format":"other"})", R"({"format":"hdmap-log-validator-1","header_seen":true})",
        R"({"format":"hdmap-log-validator-1","header_seen":false,"end_seen":true,)"
        R"("frames":0,"last_timestamp_ns":{}})"}) {
    DriveLogValidator w;
    ASSERT_TRUE(w.RestoreState(saved).ok());
    EXPECT_EQ(w.RestoreState(bad).code(), StatusCode::kDataLoss) << bad;
    EXPECT_EQ(w.frames_checked(), 5u) << bad;
  }
}

}  // namespace
}  // namespace hdmap::storage
