// Pose files (tools/import pose_file.hpp): TUM, CSV, KITTI poses and calibration files, and the
// errors for malformed input (with file and line).
#include <gtest/gtest.h>

#include "hdmap/tools/import/pose_file.hpp"
#include "import_fixtures.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {
using testing::kDeg;
using testing::WriteText;

class PoseFiles : public ::testing::Test {
 protected:
  std::string File(const std::string& name, const std::string& text) {
    const std::string p = tmp_.path() + "/" + name;
    WriteText(p, text);
    return p;
  }
  testing::TempDir tmp_;
};

TEST_F(PoseFiles, TumRoundTrip) {
  std::vector<StampedPose> in;
  for (int i = 0; i < 5; ++i) {
    StampedPose p;
    p.has_time = true;
    p.t_ns = 1317024145123456789LL + i * 100000000LL;
    p.T = core::PoseFromXyzRpy(700000.5 + i, 5300000.25 - i, 110.0, 0.01 * i, -0.02, 1.5 + 0.1 * i);
    in.push_back(p);
  }
  const std::string path = tmp_.path() + "/t.tum";
  ASSERT_TRUE(WriteTumPoses(path, in).ok());
  auto out = ReadTumPoses(path);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ASSERT_EQ(out->size(), in.size());
  for (size_t i = 0; i < in.size(); ++i) {
    // Seconds with 9 decimals in a double: ~0.1 µs at 1.3e9 s.
    EXPECT_NEAR(static_cast<double>((*out)[i].t_ns - in[i].t_ns), 0.0, 500.0);
    EXPECT_LT(testing::TransErr((*out)[i].T, in[i].T), 1e-9);
    EXPECT_LT(testing::RotErrDeg((*out)[i].T, in[i].T), 1e-9);
  }
}

TEST_F(PoseFiles, TumCommentsAndWhitespace) {
  auto r = ReadTumPoses(
      File("a.tum", "# t x y z qx qy qz qw\n\n0.0 1 2 3 0 0 0 1\n 0.1\t4 5 6 0 0 0.7071068 0.7071068 # c\n"));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->size(), 2u);
  EXPECT_TRUE((*r)[1].has_time);
  EXPECT_EQ((*r)[1].t_ns, 100000000);
  EXPECT_NEAR((*r)[1].T.translation().x(), 4.0, 1e-12);
  EXPECT_NEAR(Eigen::AngleAxisd((*r)[1].T.linear()).angle(), M_PI / 2, 1e-6);
}

TEST_F(PoseFiles, TumErrorsNameTheLine) {
  struct Case {
    std::string text, expect;
  };
  const std::vector<Case> cases = {
      {"0 1 2 3 0 0 0 1\n0.1 1 2 3 0 0 0\n", "b.tum:2: expected 8 fields"},
      {"0 1 2 x 0 0 0 1\n", "b.tum:1: not a finite number: 'x'"},
      {"0 1 2 3 0 0 0 2\n", "b.tum:1: not a unit quaternion (norm 2)"},
      {"0 1 2 nan 0 0 0 1\n", "b.tum:1: not a finite number: 'nan'"},
      {"1 1 2 3 0 0 0 1\n0.5 1 2 3 0 0 0 1\n", "b.tum:2: timestamp goes back in time"},
      {"# only a comment\n", "no poses"},
  };
  for (const auto& c : cases) {
    const Status s = ReadTumPoses(File("b.tum", c.text)).status();
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << c.text;
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << s.ToString();
  }
  EXPECT_EQ(ReadTumPoses(tmp_.path() + "/missing.tum").status().code(), StatusCode::kNotFound);
}

TEST_F(PoseFiles, CsvWithQuaternionsOrAngles) {
  auto q = ReadCsvPoses(
      File("q.csv", "Timestamp, X, Y, Z, QX, QY, QZ, QW, quality\n0.5,1,2,3,0,0,0,1,9\n0.6,2,2,3,0,0,0,1,9\n"));
  ASSERT_TRUE(q.ok()) << q.status().ToString();
  ASSERT_EQ(q->size(), 2u);
  EXPECT_EQ((*q)[0].t_ns, 500000000);
  EXPECT_EQ((*q)[1].T.translation(), core::Vec3(2, 2, 3));
  auto e = ReadCsvPoses(File("e.csv", "timestamp_ns,x,y,z,roll,pitch,yaw\n1317024145000000001,1,2,3,0.1,0.2,0.3\n"));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_EQ((*e)[0].t_ns, 1317024145000000001LL);  // integer nanoseconds stay exact
  EXPECT_LT(testing::RotErrDeg((*e)[0].T, core::PoseFromXyzRpy(1, 2, 3, 0.1, 0.2, 0.3)), 1e-12);
  auto n = ReadCsvPoses(File("n.csv", "x,y,z,qw,qx,qy,qz\n1,2,3,1,0,0,0\n"));
  ASSERT_TRUE(n.ok());
  EXPECT_FALSE((*n)[0].has_time);
}

TEST_F(PoseFiles, CsvErrors) {
  struct Case {
    std::string text, expect;
  };
  const std::vector<Case> cases = {
      {"a,b,c\n", "header has no column 'x'"},
      {"x,y,z\n1,2,3\n", "needs qx,qy,qz,qw or roll,pitch,yaw"},
      {"x,y,z,roll,pitch,yaw\n1,2,3,0,0\n", "c.csv:2: expected 6 fields"},
      {"x,y,z,roll,pitch,yaw\n1,2,zz,0,0,0\n", "c.csv:2: z: not a finite number: 'zz'"},
      {"x,x,y,z,roll,pitch,yaw\n", "column 'x' appears twice"},
      {"x,y,z,roll,pitch,yaw\n", "no poses after the header"},
      {"", "empty CSV"},
  };
  for (const auto& c : cases) {
    const Status s = ReadCsvPoses(File("c.csv", c.text)).status();
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << c.text;
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << s.ToString();
  }
}

TEST_F(PoseFiles, KittiPosesAndCalibration) {
  const core::Pose A = core::PoseFromXyzRpy(1, 2, 3, 0.1, -0.2, 0.3), B = core::PoseFromXyzRpy(-4, 5, 0, 0, 0, 1);
  auto p = ReadKittiPoses(File("00.txt", testing::Matrix3x4Text(A) + "\n" + testing::Matrix3x4Text(B) + "\n"));
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  ASSERT_EQ(p->size(), 2u);
  EXPECT_LT(testing::TransErr((*p)[1].T, B), 1e-12);
  EXPECT_FALSE((*p)[0].has_time);
  EXPECT_NE(ReadKittiPoses(File("01.txt", "1 0 0 0 0 1 0 0 0 0 1\n")).status().message().find("01.txt:1: expected 12"),
            std::string::npos);
  EXPECT_NE(ReadKittiPoses(File("02.txt", "2 0 0 0 0 1 0 0 0 0 1 0\n")).status().message().find("not a rotation"),
            std::string::npos);

  auto tr =
      ReadKittiOdometryCalib(File("calib.txt", "P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: " + testing::Matrix3x4Text(A) + "\n"));
  ASSERT_TRUE(tr.ok()) << tr.status().ToString();
  EXPECT_LT(testing::TransErr(*tr, A), 1e-12);
  EXPECT_NE(ReadKittiOdometryCalib(File("c2.txt", "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")).status().message().find("no 'Tr:'"),
            std::string::npos);

  const core::Pose T = testing::KittiTVeloImu();
  auto iv = ReadKittiImuToVelo(File("calib_imu_to_velo.txt", testing::KittiImuToVeloText(T)));
  ASSERT_TRUE(iv.ok()) << iv.status().ToString();
  EXPECT_LT(testing::TransErr(*iv, T), 1e-12);
  EXPECT_LT(testing::RotErrDeg(*iv, T), 1e-9);
  EXPECT_EQ(ReadKittiImuToVelo(File("c3.txt", "R: 1 0 0 0 1 0 0 0 1\n")).status().code(), StatusCode::kInvalidArgument);
}

TEST(PoseFormat, Names) {
  EXPECT_EQ(*ParsePoseFormat("TUM"), PoseFormat::kTum);
  EXPECT_EQ(*ParsePoseFormat("csv"), PoseFormat::kCsv);
  EXPECT_EQ(ParsePoseFormat("g2o").status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace hdmap::tools
