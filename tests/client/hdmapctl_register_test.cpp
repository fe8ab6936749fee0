// hdmapctl register, run as a real process on real files.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <memory>

#include <nlohmann/json.hpp>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "testing/scenes.hpp"
#include "testing/cli_run.hpp"
#include "testing/temp_dir.hpp"

namespace {

using hdmap::testing::CliRun;
using hdmap::testing::Hdmapctl;

class RegisterCli : public ::testing::Test {
 protected:
  void SetUp() override {
    using namespace hdmap;
    const core::Pose T = core::PoseFromXyzRpy(0.3, -0.2, 0.05, 0.0087, -0.0087, 0.0175);  // 0.5°, -0.5°, 1°
    truth_ = T;
    ASSERT_TRUE(tools::WritePcd(dir_.path() + "/target.pcd", core::VoxelDownsample(hdmap::testing::StreetScene(1), 0.1)).ok());
    ASSERT_TRUE(
        tools::WritePcd(dir_.path() + "/source.pcd", core::Transformed(T.inverse(), hdmap::testing::StreetScene(2))).ok());
  }
  hdmap::testing::TempDir dir_;
  hdmap::core::Pose truth_;
};

TEST_F(RegisterCli, JsonResultRecoversTheTransform) {
  const CliRun r = Hdmapctl("--json register --source " + dir_.path() + "/source.pcd --target " + dir_.path() +
                             "/target.pcd --source-voxel 0.2 --target-voxel 0.1 --resolution 3 1",
                         dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* key : {"transform", "converged", "iterations", "time_ms", "map_build_ms", "score",
                          "transform_probability", "nvtl", "covariance", "degenerate", "points_used"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_TRUE(j["converged"].get<bool>());
  ASSERT_EQ(j["transform"].size(), 4u);
  ASSERT_EQ(j["covariance"].size(), 6u);
  Eigen::Matrix4d m;
  for (int i = 0; i < 4; ++i)
    for (int k = 0; k < 4; ++k) m(i, k) = j["transform"][i][k].get<double>();
  EXPECT_LT((m.block<3, 1>(0, 3) - truth_.translation()).norm(), 0.01);
  EXPECT_LT(hdmap::core::RotationAngle(m.block<3, 3>(0, 0), truth_.linear()), 0.05 * M_PI / 180);
  EXPECT_GT(j["points_used"].get<int>(), 1000);
}

// The default is the documented best: the 3 m -> 1 m pyramid, not one 1 m level.
TEST_F(RegisterCli, DefaultResolutionsAreTheThreeThenOneMetrePyramid) {
  const std::string base = "--json register --source " + dir_.path() + "/source.pcd --target " + dir_.path() +
                           "/target.pcd --source-voxel 0.2 --target-voxel 0.1";
  const CliRun d = Hdmapctl(base, dir_.path());
  const CliRun pyramid = Hdmapctl(base + " --resolution 3 1", dir_.path());
  const CliRun one = Hdmapctl(base + " --resolution 1", dir_.path());
  ASSERT_EQ(d.exit_code, 0) << d.err;
  ASSERT_EQ(pyramid.exit_code, 0) << pyramid.err;
  ASSERT_EQ(one.exit_code, 0) << one.err;
  const auto jd = nlohmann::json::parse(d.out), jp = nlohmann::json::parse(pyramid.out),
             j1 = nlohmann::json::parse(one.out);
  EXPECT_EQ(jd["transform"], jp["transform"]);
  EXPECT_EQ(jd["iterations"], jp["iterations"]);
  EXPECT_NE(jd["transform"], j1["transform"]) << "one 1 m level gives other digits (it is not the default)";
}

TEST_F(RegisterCli, InitFromFlagsAndFromAMatrixFileAgree) {
  std::ofstream(dir_.path() + "/init.txt") << "# identity\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
  const std::string base = "--json register --source " + dir_.path() + "/source.pcd --target " + dir_.path() +
                           "/target.pcd --source-voxel 0.2 --target-voxel 0.1";
  const CliRun a = Hdmapctl(base + " --init \"0 0 0 0 0 0\"", dir_.path());
  const CliRun b = Hdmapctl(base + " --init-file " + dir_.path() + "/init.txt", dir_.path());
  ASSERT_EQ(a.exit_code, 0) << a.err;
  ASSERT_EQ(b.exit_code, 0) << b.err;
  EXPECT_EQ(nlohmann::json::parse(a.out)["transform"], nlohmann::json::parse(b.out)["transform"]);
}

TEST_F(RegisterCli, BadInputGivesAMessageAndTheDocumentedExitCode) {
  const std::string t = " --target " + dir_.path() + "/target.pcd";
  CliRun r = Hdmapctl("register --source " + dir_.path() + "/missing.pcd" + t, dir_.path());
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_NE(r.err.find("missing.pcd"), std::string::npos) << r.err;
  r = Hdmapctl("register --source " + dir_.path() + "/source.pcd" + t + " --neighbors 5", dir_.path());
  EXPECT_EQ(r.exit_code, 2);
  r = Hdmapctl("register --source " + dir_.path() + "/source.pcd" + t + " --init \"1 2 3\"", dir_.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--init"), std::string::npos) << r.err;
  r = Hdmapctl("register --source " + dir_.path() + "/source.pcd" + t + " --init \"0 0 nan 0 0 0\"", dir_.path());
  EXPECT_EQ(r.exit_code, 2);
  r = Hdmapctl("register --source " + dir_.path() + "/source.pcd", dir_.path());  // --target missing
  EXPECT_EQ(r.exit_code, 2);
  // A .bin whose size fits neither record layout.
  std::ofstream(dir_.path() + "/odd.bin", std::ios::binary) << std::string(13, 'x');
  r = Hdmapctl("register --source " + dir_.path() + "/odd.bin" + t, dir_.path());
  EXPECT_EQ(r.exit_code, 2);
  // A corrupt PCD.
  std::ofstream(dir_.path() + "/bad.pcd") << "not a pcd\n";
  r = Hdmapctl("register --source " + dir_.path() + "/bad.pcd" + t, dir_.path());
  EXPECT_EQ(r.exit_code, 3) << r.err;
  // No overlap: runs, reports not converged, exit 1.
  r = Hdmapctl("--json register --source " + dir_.path() + "/source.pcd" + t + " --init \"900 900 0 0 0 0\"",
               dir_.path());
  EXPECT_EQ(r.exit_code, 1) << r.err;
  EXPECT_FALSE(nlohmann::json::parse(r.out)["converged"].get<bool>());
}

TEST_F(RegisterCli, BinLayoutAmbiguityIsReported) {
  // 48 points: 768 bytes fits both 16-byte and 12-byte records.
  std::ofstream f(dir_.path() + "/amb.bin", std::ios::binary);
  std::vector<float> v(192, 1.0f);
  f.write(reinterpret_cast<const char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(float)));
  f.close();
  const CliRun r = Hdmapctl("register --source " + dir_.path() + "/amb.bin --target " + dir_.path() + "/target.pcd",
                         dir_.path());
  EXPECT_NE(r.err.find("assumed x y z i"), std::string::npos) << r.err;
}

TEST(HdmapctlCli, VersionAndHelp) {
  hdmap::testing::TempDir dir;
  CliRun r = Hdmapctl("--version", dir.path());
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("hdmapctl "), std::string::npos);
  r = Hdmapctl("--no-such-flag", dir.path());
  EXPECT_EQ(r.exit_code, 2);
  r = Hdmapctl("--server 127.0.0.1:1 server info", dir.path());
  EXPECT_EQ(r.exit_code, 4) << r.err;  // nothing listens on port 1: service error
}

}  // namespace
