// The drive-log file format is versioned (log_format.hpp, docs/formats.md): a committed log of
// every format version must stay readable forever, and the writer must keep producing the
// current version's bytes. HDMAP_WRITE_GOLDEN=1 logio_test rewrites the current version's file.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>

#include "hdmap/logformat/log_format.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "log_test_util.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::storage {
namespace {

namespace fs = std::filesystem;
const fs::path kGoldenDir = fs::path(HDMAP_SOURCE_DIR) / "tests" / "storage" / "golden";

// The golden log's content: a header and three frames of 40 points each, deterministic.
struct GoldenLog {
  hdmap::v1::DriveLogHeader header = testing::MakeHeader();
  std::vector<hdmap::v1::DriveLogFrame> frames;
  GoldenLog() {
    for (uint64_t i = 0; i < 3; ++i) frames.push_back(testing::MakeFrame(i, 40, static_cast<uint32_t>(i + 1)));
  }
};

std::string WriteGolden(const std::string& path) {
  const GoldenLog g;
  LogWriterConfig wc;
  wc.sync = false;
  wc.overwrite = true;
  auto w = LogWriter::Open(path, wc);
  EXPECT_TRUE(w.ok()) << w.status().ToString();
  if (!w.ok()) return {};
  EXPECT_TRUE((*w)->WriteHeader(g.header).ok());
  for (const auto& f : g.frames) EXPECT_TRUE((*w)->WriteFrame(f).ok());
  EXPECT_TRUE((*w)->Close().ok());
  return testing::ReadFileBytes(path);
}

fs::path GoldenPath(uint32_t version) { return kGoldenDir / ("drive_log_v" + std::to_string(version) + ".hdlog"); }

TEST(DriveLogGolden, LogsOfEveryFormatVersionStillRead) {
  if (std::getenv("HDMAP_WRITE_GOLDEN")) WriteGolden(GoldenPath(kLogFormatVersion).string());
  const GoldenLog g;
  for (uint32_t v = 1; v <= kLogFormatVersion; ++v) {
    const fs::path f = GoldenPath(v);
    ASSERT_TRUE(fs::exists(f)) << f;
    auto r = LogReader::Open(f.string());
    ASSERT_TRUE(r.ok()) << f << ": " << r.status().ToString();
    auto h = (*r)->ReadHeader();
    ASSERT_TRUE(h.ok()) << h.status().ToString();
    EXPECT_EQ(h->SerializeAsString(), g.header.SerializeAsString()) << f;
    hdmap::v1::DriveLogFrame frame;
    size_t n = 0;
    while (true) {
      auto more = (*r)->Next(&frame);
      ASSERT_TRUE(more.ok()) << more.status().ToString();
      if (!*more) break;
      ASSERT_LT(n, g.frames.size());
      EXPECT_EQ(frame.SerializeAsString(), g.frames[n].SerializeAsString()) << f << " frame " << n;
      ++n;
    }
    EXPECT_EQ(n, g.frames.size()) << f;
  }
}

TEST(DriveLogGolden, TheWriterStillWritesTheCurrentVersionsBytes) {
  ::hdmap::testing::TempDir dir;
  const std::string written = WriteGolden(dir.path() + "/golden.hdlog");
  const std::string golden = testing::ReadFileBytes(GoldenPath(kLogFormatVersion).string());
  ASSERT_FALSE(golden.empty());
  EXPECT_EQ(written.size(), golden.size());
  EXPECT_TRUE(written == golden) << "the drive-log bytes changed: bump kLogFormatVersion and add a golden file";
}

}  // namespace
}  // namespace hdmap::storage
