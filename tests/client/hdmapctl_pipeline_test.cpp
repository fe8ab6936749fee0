// hdmapctl pipeline run, as a real process: a simulated base map and changed drive (hdmapctl sim
// + map build, as make demo), the pipeline offline against the map directory, its JSON (regions,
// frames, diagnostics), the text form, and the exit codes of bad input (docs/cli.md).
#include <gtest/gtest.h>

#include <filesystem>

#include <nlohmann/json.hpp>

#include "testing/cli_run.hpp"
#include "testing/temp_dir.hpp"

namespace {
using hdmap::testing::CliRun;
using hdmap::testing::Hdmapctl;

class PipelineCli : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    tmp_ = new hdmap::testing::TempDir();
    const std::string d = tmp_->path();
    const std::string common = " --seed 3 --length-m 120 --beams 32 --threads 2";
    CliRun r = Hdmapctl("sim --scenario base --log-poses" + common + " --out " + d + "/base", d);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    r = Hdmapctl("map build --log " + d + "/base/log.hdlog --out " + d + "/map --pose-source log --projector " + d +
                     "/base/map_projector_info.yaml --map-id sim --voxel 0.1 --min-range 2 --no-sync",
                 d);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    r = Hdmapctl("sim --scenario changed --drive-seed 103" + common + " --out " + d + "/drive", d);
    ASSERT_EQ(r.exit_code, 0) << r.err;
  }
  static void TearDownTestSuite() { delete tmp_; }
  static CliRun Run(const std::string& args) { return Hdmapctl(args, tmp_->path()); }
  static std::string D() { return tmp_->path(); }
  static hdmap::testing::TempDir* tmp_;
};
hdmap::testing::TempDir* PipelineCli::tmp_ = nullptr;

TEST_F(PipelineCli, RunsTheDriveAgainstTheMapDirectoryAndExplainsWhatItDidNotReport) {
  CliRun r =
      Run("--json pipeline run --map " + D() + "/map --log " + D() + "/drive/log.hdlog --diagnostics --threads 2");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* key : {"map_id", "log_id", "stats", "regions", "frames", "unreported"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["map_id"], "sim");
  const auto& frames = j["frames"];
  ASSERT_GT(frames.size(), 50u);
  size_t accepted = 0;
  for (const auto& f : frames) {
    accepted += f["accepted"].get<bool>();
    if (f["accepted"].get<bool>()) {
      EXPECT_EQ(f["position"].size(), 3u);
    }
  }
  EXPECT_GE(accepted * 10, frames.size() * 9);
  // The changed world has changes along this route; every region has its box and type.
  ASSERT_GT(j["regions"].size(), 0u) << r.out;
  for (const auto& reg : j["regions"]) {
    const std::string type = reg["type"];
    EXPECT_TRUE(type == "added" || type == "removed" || type == "changed") << type;
    EXPECT_GT(reg["volume_m3"].get<double>(), 0.0);
  }
  // Diagnostics name the threshold each unreported cluster missed, with the figures.
  ASSERT_GT(j["unreported"].size(), 0u);
  for (const auto& u : j["unreported"]) {
    ASSERT_GT(u["reasons"].size(), 0u);
    const std::string first = u["reasons"][0];
    EXPECT_TRUE(first.find("cluster.") == 0 || first.find("change.") == 0) << first;
  }
  EXPECT_EQ(j["stats"]["frames_accepted"].get<size_t>(), accepted);

  // The text form prints the same regions; --set changes a setting (no region survives a
  // support floor of 1e6 looks).
  r = Run("pipeline run --map " + D() + "/map --log " + D() +
          "/drive/log.hdlog --threads 2 --set cluster.min_support_looks=1e6");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find(", 0 regions;"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("frame 0 "), std::string::npos) << r.out;
}

TEST_F(PipelineCli, BadInputExitsWithTheDocumentedCodes) {
  CliRun r = Run("pipeline run --map " + D() + "/map --log " + D() + "/no-such.hdlog");
  EXPECT_EQ(r.exit_code, 3) << r.err;
  EXPECT_NE(r.err.find("no such file"), std::string::npos) << r.err;
  r = Run("pipeline run --map " + D() + "/no-such-map --log " + D() + "/drive/log.hdlog");
  EXPECT_EQ(r.exit_code, 3) << r.err;
  r = Run("pipeline run --map " + D() + "/map --log " + D() + "/drive/log.hdlog --set change.nope=1");
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("unknown setting 'change.nope'"), std::string::npos) << r.err;
  r = Run("pipeline run --map " + D() + "/map --log " + D() + "/drive/log.hdlog --set change.added_min_ratio=2");
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("change.added_min_ratio"), std::string::npos) << r.err;
  r = Run("pipeline run --map " + D() + "/map");
  EXPECT_EQ(r.exit_code, 2) << r.err;
}

}  // namespace
