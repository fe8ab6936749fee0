// hdmapctl sim, run as a real process: files, JSON output, reproducible bytes, exit codes.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "hdmap/storage/log/log_reader.hpp"
#include "testing/cli_run.hpp"
#include "testing/temp_dir.hpp"

namespace {

using hdmap::testing::CliRun;
using hdmap::testing::Hdmapctl;

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

const std::string kSmall = " --seed 5 --length-m 60 --beams 16 --azimuth-res-deg 2 --no-sync";

TEST(SimCli, WritesTheLogAndTruthFilesAndReportsJson) {
  hdmap::testing::TempDir dir;
  const std::string out = dir.path() + "/run";
  const CliRun r =
      Hdmapctl("--json sim --scenario changed+dynamic --actors-per-km 100 --out " + out + kSmall, dir.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* key : {"log", "scenario", "seed", "drive_seed", "frames", "rays", "points", "dynamic_points",
                          "changes", "mask_voxels", "actors", "time_ms", "points_per_s", "truth"}) {
    EXPECT_TRUE(j.contains(key)) << key;
  }
  EXPECT_EQ(j["scenario"], "changed+dynamic");
  EXPECT_EQ(j["log"], out + "/log.hdlog");
  EXPECT_GT(j["frames"].get<int>(), 50);
  EXPECT_GT(j["dynamic_points"].get<int>(), 0);
  for (const char* f : {"log.hdlog", "trajectory_vehicle.tum", "trajectory_sensor.tum", "frames.csv", "world.json",
                        "map_projector_info.yaml", "changes.json", "change_mask.csv", "actors.csv"}) {
    EXPECT_TRUE(std::filesystem::exists(out + "/" + f)) << f;
  }
  auto reader = hdmap::storage::LogReader::Open(out + "/log.hdlog");
  ASSERT_TRUE(reader.ok());
  auto header = (*reader)->ReadHeader();
  ASSERT_TRUE(header.ok());
  EXPECT_EQ(header->log_id(), "sim-changed-dynamic-s5-d5");
  const auto world = nlohmann::json::parse(ReadFile(out + "/world.json"));
  EXPECT_EQ(world["summary"]["frames"], j["frames"]);
  EXPECT_EQ(world["lidar"]["beams"], 16);
}

TEST(SimCli, SameArgumentsGiveTheSameBytes) {
  hdmap::testing::TempDir dir;
  ASSERT_EQ(Hdmapctl("sim --scenario dynamic --out " + dir.path() + "/a" + kSmall, dir.path()).exit_code, 0);
  ASSERT_EQ(Hdmapctl("sim --scenario dynamic --threads 1 --out " + dir.path() + "/b" + kSmall, dir.path()).exit_code,
            0);
  for (const char* f : {"log.hdlog", "trajectory_sensor.tum", "frames.csv", "world.json", "actors.csv"}) {
    EXPECT_TRUE(ReadFile(dir.path() + "/a/" + f) == ReadFile(dir.path() + "/b/" + f)) << f;
  }
  // A different drive seed changes the log, not the truth trajectory.
  ASSERT_EQ(Hdmapctl("sim --scenario dynamic --drive-seed 6 --out " + dir.path() + "/c" + kSmall, dir.path()).exit_code,
            0);
  EXPECT_FALSE(ReadFile(dir.path() + "/a/log.hdlog") == ReadFile(dir.path() + "/c/log.hdlog"));
  EXPECT_TRUE(ReadFile(dir.path() + "/a/trajectory_vehicle.tum") == ReadFile(dir.path() + "/c/trajectory_vehicle.tum"));
}

TEST(SimCli, BadArgumentsAndExistingOutputAreUsageErrors) {
  hdmap::testing::TempDir dir;
  const std::string out = " --out " + dir.path() + "/x";
  CliRun r = Hdmapctl("sim --scenario chaos" + out + kSmall, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("scenario"), std::string::npos) << r.err;
  r = Hdmapctl("sim --beams 0" + out, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("beams"), std::string::npos) << r.err;
  r = Hdmapctl("sim --dropout 1.5" + out, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  r = Hdmapctl("sim --length-m 40", dir.path());  // --out missing
  EXPECT_EQ(r.exit_code, 2);
  ASSERT_EQ(Hdmapctl("sim" + out + kSmall, dir.path()).exit_code, 0);
  r = Hdmapctl("sim" + out + kSmall, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("--overwrite"), std::string::npos) << r.err;
  EXPECT_EQ(Hdmapctl("sim --overwrite" + out + kSmall, dir.path()).exit_code, 0);
  // An output path that is a file.
  std::ofstream(dir.path() + "/file") << "x";
  r = Hdmapctl("sim --out " + dir.path() + "/file" + kSmall, dir.path());
  EXPECT_EQ(r.exit_code, 2);
  EXPECT_NE(r.err.find("not a directory"), std::string::npos) << r.err;
}

}  // namespace
