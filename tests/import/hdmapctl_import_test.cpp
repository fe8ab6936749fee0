// hdmapctl import / map, run as a real process on fixtures the test writes: the documented JSON
// keys, the whole chain (import → map build → map info → export → import autoware), and the exit
// codes of bad input (docs/cli.md).
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>

#include <nlohmann/json.hpp>

#include "hdmap/tools/import/pose_file.hpp"
#include "kitti_fixture.hpp"
#include "testing/cli_run.hpp"
#include "testing/temp_dir.hpp"

namespace {
namespace fs = std::filesystem;
using namespace hdmap;
namespace testing = hdmap::testing;

using hdmap::testing::CliRun;
using hdmap::testing::Hdmapctl;

class ImportCli : public ::testing::Test {
 protected:
  void SetUp() override {
    d_ = tmp_.path();
    testing::Mkdir(d_ + "/clouds");
    std::vector<tools::StampedPose> poses;
    int i = 0;
    for (const auto& T : testing::DrivePoses(4)) {
      testing::WriteBin(d_ + "/clouds/" + std::to_string(i) + ".bin", testing::ScanFrom(T, 900 + i), false);
      tools::StampedPose p;
      p.has_time = true;
      p.t_ns = testing::kFixtureT0 + i * 100000000LL;
      p.T = T;
      poses.push_back(p);
      ++i;
    }
    ASSERT_TRUE(tools::WriteTumPoses(d_ + "/poses.tum", poses).ok());
  }
  CliRun Run(const std::string& args) { return Hdmapctl(args, d_); }
  testing::TempDir tmp_;
  std::string d_;
};

TEST_F(ImportCli, SequenceToMapToAutowareAndBack) {
  CliRun r = Run("--json import sequence --clouds " + d_ + "/clouds --poses " + d_ +
                 "/poses.tum --format tum --bin-fields xyz --no-sync --out " + d_ + "/seq.hdlog");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto j = nlohmann::json::parse(r.out);
  for (const char* key : {"log", "layout", "frames", "points", "dropped_points", "first_timestamp_ns",
                          "last_timestamp_ns", "local_frame", "notes"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["frames"], 4);
  EXPECT_EQ(j["first_timestamp_ns"], testing::kFixtureT0);

  r = Run("--json map build --log " + d_ + "/seq.hdlog --out " + d_ + "/map --refine --no-sync --poses-out " + d_ +
          "/used.tum");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  for (const char* key : {"map_dir", "map_id", "job_id", "frame", "pose_source", "projector", "frames_read",
                          "frames_used", "points_inserted", "refine", "tiles", "resolutions", "cells_per_layer",
                          "tile_bytes", "peak_resident_tiles", "time_ms"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["frames_used"], 4);
  EXPECT_EQ(j["pose_source"], "log");
  EXPECT_EQ(j["refine"]["accepted"], 3);
  EXPECT_GT(j["tiles"].get<int>(), 0);
  auto used = tools::ReadTumPoses(d_ + "/used.tum");
  ASSERT_TRUE(used.ok());
  EXPECT_EQ(used->size(), 4u);

  r = Run("--json map info --map " + d_ + "/map");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["map_id"], "seq");
  EXPECT_EQ(j["provenance"]["seq"].get<uint64_t>() > 0, true);
  const auto cells = j["cells_per_layer"];

  r = Run("--json map export --map " + d_ + "/map --autoware " + d_ + "/aw --no-sync");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["resolution"], 1.0);
  EXPECT_TRUE(fs::exists(d_ + "/aw/pointcloud_map_metadata.yaml"));
  EXPECT_TRUE(fs::exists(d_ + "/aw/map_projector_info.yaml"));
  // Exporting again needs --overwrite (usage error, exit 2, saying so).
  r = Run("map export --map " + d_ + "/map --autoware " + d_ + "/aw");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--overwrite"), std::string::npos) << r.err;

  r = Run("--json import autoware --map " + d_ + "/aw --out " + d_ + "/back --no-sync");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["points_outside_cells"], 0);
  EXPECT_GT(j["tiles"].get<int>(), 0);
  r = Run("map info --map " + d_ + "/back");
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("provenance: autoware"), std::string::npos) << r.out;
}

TEST_F(ImportCli, KittiLayouts) {
  const auto raw = testing::MakeKittiRaw(d_ + "/raw", 3);
  CliRun r = Run("--json import kitti --velodyne " + raw.velodyne_dir + " --oxts " + raw.oxts_dir + " --out " + d_ +
                 "/raw.hdlog --no-sync");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["layout"], "kitti-raw");
  // GNSS/INS poses: the map frame is LocalCartesian at the first fix.
  r = Run("--json map build --log " + d_ + "/raw.hdlog --out " + d_ + "/rawmap --no-sync");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["pose_source"], "gnss");
  EXPECT_NE(testing::ReadFileText(d_ + "/rawmap/map_projector_info.yaml").find("LocalCartesian"), std::string::npos);

  const auto odo = testing::MakeKittiOdometry(d_ + "/odo", 3);
  r = Run("import kitti --velodyne " + odo.velodyne_dir + " --poses " + odo.poses_file + " --out " + d_ +
          "/odo.hdlog --no-sync");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("kitti_odometry_velo0"), std::string::npos) << r.out;
}

TEST_F(ImportCli, BadInputGivesAMessageAndTheDocumentedExitCode) {
  // Neither layout / both layouts.
  CliRun r = Run("import kitti --velodyne " + d_ + "/clouds --out " + d_ + "/x.hdlog");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--oxts"), std::string::npos) << r.err;
  r = Run("import kitti --velodyne " + d_ + "/clouds --oxts a --poses b --out " + d_ + "/x.hdlog");
  EXPECT_EQ(r.exit_code, 2);
  // A missing folder: exit 3, naming it.
  r = Run("import kitti --velodyne " + d_ + "/nowhere --poses " + d_ + "/poses.tum --out " + d_ + "/x.hdlog");
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_NE(r.err.find("nowhere"), std::string::npos) << r.err;
  // Bad flag values.
  r = Run("import sequence --clouds " + d_ + "/clouds --poses " + d_ + "/poses.tum --format g2o --out " + d_ +
          "/x.hdlog");
  EXPECT_EQ(r.exit_code, 2);
  r = Run("import sequence --clouds " + d_ + "/clouds --poses " + d_ + "/poses.tum --extrinsics \"1 2\" --out " + d_ +
          "/x.hdlog");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--extrinsics"), std::string::npos) << r.err;
  // A malformed pose file names its line; mismatched counts say both numbers.
  testing::WriteText(d_ + "/bad.tum", "0 0 0 0 0 0 0 1\n0.1 0 0 zero 0 0 0 1\n");
  r = Run("import sequence --clouds " + d_ + "/clouds --poses " + d_ + "/bad.tum --out " + d_ + "/x.hdlog");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("bad.tum:2: not a finite number: 'zero'"), std::string::npos) << r.err;
  testing::WriteText(d_ + "/short.tum", "0 0 0 0 0 0 0 1\n");
  r = Run("import sequence --clouds " + d_ + "/clouds --poses " + d_ + "/short.tum --out " + d_ + "/x.hdlog");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("4 clouds"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(d_ + "/x.hdlog"));
  // An existing log needs --overwrite.
  const std::string ok = "import sequence --clouds " + d_ + "/clouds --poses " + d_ +
                         "/poses.tum --bin-fields xyz --no-sync --out " + d_ + "/s.hdlog";
  ASSERT_EQ(Run(ok).exit_code, 0);
  r = Run(ok);
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--overwrite"), std::string::npos) << r.err;
  EXPECT_EQ(Run(ok + " --overwrite").exit_code, 0);
  // map build on a corrupt log: exit 3 with the chunk and offset.
  std::string bytes = testing::ReadFileText(d_ + "/s.hdlog");
  bytes[bytes.size() / 2] ^= 0x11;
  testing::WriteText(d_ + "/corrupt.hdlog", bytes);
  r = Run("map build --log " + d_ + "/corrupt.hdlog --out " + d_ + "/m --no-sync");
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_NE(r.err.find("chunk"), std::string::npos) << r.err;
  r = Run("map build --log " + d_ + "/s.hdlog --out " + d_ + "/m --pose-source wheel");
  EXPECT_EQ(r.exit_code, 2);
  r = Run("map build --log " + d_ + "/s.hdlog --out " + d_ + "/m --resolutions 3");
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("does not divide"), std::string::npos) << r.err;
  // Not a map directory.
  r = Run("map info --map " + d_ + "/clouds");
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_NE(r.err.find("no map.yaml"), std::string::npos) << r.err;
  r = Run("map export --map " + d_ + "/clouds --autoware " + d_ + "/aw");
  EXPECT_EQ(r.exit_code, 3);
  // An Autoware folder without metadata or a projector.
  r = Run("import autoware --map " + d_ + "/clouds --out " + d_ + "/m2");
  EXPECT_EQ(r.exit_code, 3);
  EXPECT_NE(r.err.find("map_projector_info.yaml"), std::string::npos) << r.err;
}

}  // namespace
