// Replays each fuzz target (fuzz_targets.hpp) over its committed corpus, so every build (ASan in
// CI) re-runs what the fuzzers found, and checks that the seeds are what the writers produce
// today (HDMAP_WRITE_CORPUS=1 rewrites them) and that the valid seeds parse: the fuzzers start
// from inputs that reach the deep parsers, not from noise.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>

#include "../storage/log_test_util.hpp"
#include "fuzz_targets.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "hdmap/errordetails/error_details.hpp"
#include "hdmap/storage/projector_yaml.hpp"
#include "hdmap/v1/jobs.pb.h"
#include "page_token.hpp"
#include "log_repack.hpp"
#include "log_stream_validator.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::fuzz {
namespace {

namespace fs = std::filesystem;
const fs::path kCorpus = HDMAP_FUZZ_CORPUS;

std::string ReadAll(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}

// A valid three-frame log (two sensors, GNSS, INS, odometry, poses, time offsets, labels, rings).
std::string ValidLog() {
  ::hdmap::testing::TempDir tmp;
  const std::string path = tmp.path() + "/seed.hdlog";
  storage::LogWriterConfig wc;
  wc.sync = false;
  auto w = storage::LogWriter::Open(path, wc);
  EXPECT_TRUE(w.ok());
  EXPECT_TRUE((*w)->WriteHeader(::hdmap::testing::MakeHeader()).ok());
  for (uint64_t i = 0; i < 3; ++i) {
    hdmap::v1::DriveLogFrame f = ::hdmap::testing::MakeFrame(i, 40, 3);
    auto scan = storage::UnpackLidarScan(f.points());
    scan->ring.resize(scan->size());
    for (size_t k = 0; k < scan->size(); ++k) scan->ring[k] = static_cast<uint16_t>(k % 64);
    EXPECT_TRUE(storage::PackLidarScan(*scan, f.mutable_points()).ok());
    EXPECT_TRUE((*w)->WriteFrame(f).ok());
  }
  EXPECT_TRUE((*w)->Close().ok());
  return ReadAll(path);
}

std::map<std::string, std::map<std::string, std::string>> Seeds() {
  const std::string log = ValidLog();
  std::map<std::string, std::map<std::string, std::string>> s;
  const std::string raw = std::string(1, '\0') + log, records = RecordsOf(log);
  EXPECT_FALSE(records.empty());
  EXPECT_EQ(RepackLog(records), log);  // the structured mode re-encodes the same log
  EXPECT_EQ(RepackLog(raw), log);
  s["drive_log"] = {{"seed_valid", raw}, {"seed_records", records}, {"seed_truncated", raw.substr(0, raw.size() / 2)}};
  s["upload_stream"] = {{"seed_valid", std::string("\x01\x07", 2) + raw},
                        {"seed_records", std::string("\x20\x03", 2) + records},
                        {"seed_bytewise", std::string("\x00\x00", 2) + raw.substr(0, raw.size() / 3)}};
  s["projector_yaml"] = {
      {"seed_local_cartesian",
       "projector_type: LocalCartesian\nvertical_datum: WGS84\nmap_origin:\n  latitude: 35.6762\n  longitude: "
       "139.6503\n  altitude: 40.5\n"},
      {"seed_utm",
       "projector_type: LocalCartesianUTM\nvertical_datum: WGS84\nmap_origin:\n  latitude: 49.011\n  "
       "longitude: 8.4165\n  altitude: 115\n"},
      {"seed_mgrs", "projector_type: MGRS\nvertical_datum: WGS84\nmgrs_grid: 54SUE\n"},
      {"seed_tm",
       "projector_type: TransverseMercator\nvertical_datum: WGS84\nmap_origin:\n  latitude: 0\n  "
       "longitude: 9\n  altitude: 0\nscale_factor: 0.9996\n"}};
  s["error_details"] = {
      {"seed_not_found",
       errordetails::Encode(Status::NotFound("map_id: no map 'x'").WithReason("MAP_NOT_FOUND").WithResource("map", "x").WithField("map_id"))},
      {"seed_unavailable", errordetails::Encode(Status::Unavailable("server shutting down").WithRetryAfterMs(250))}};
  hdmap::v1::ListJobsRequest jobs;
  jobs.set_map_id("city");
  jobs.set_page_size(50);
  s["page_token"] = {{"seed_valid", server::EncodePageToken("ListJobs", jobs, {"1735000000000000000", "job-1"})},
                     {"seed_other_rpc", server::EncodePageToken("ListTiles", jobs, {"7", "0,1"})}};
  return s;
}

const std::map<std::string, std::function<int(const uint8_t*, size_t)>>& Targets() {
  static const std::map<std::string, std::function<int(const uint8_t*, size_t)>> t = {
      {"drive_log", DriveLogOneInput},
      {"upload_stream", UploadStreamOneInput},
      {"projector_yaml", ProjectorYamlOneInput},
      {"error_details", ErrorDetailsOneInput},
      {"page_token", PageTokenOneInput}};
  return t;
}

TEST(FuzzCorpus, SeedsAreWhatTheWritersProduceAndTheValidOnesParse) {
  const auto seeds = Seeds();
  for (const auto& [target, files] : seeds) {
    for (const auto& [name, bytes] : files) {
      const fs::path p = kCorpus / target / name;
      if (std::getenv("HDMAP_WRITE_CORPUS")) std::ofstream(p, std::ios::binary) << bytes;
      EXPECT_EQ(ReadAll(p), bytes) << p << " differs from today's writer (HDMAP_WRITE_CORPUS=1 rewrites it)";
    }
  }
  // The valid log reads whole; the stream validator accepts it whole; the YAML seeds parse.
  const std::string log = RepackLog(seeds.at("drive_log").at("seed_valid"));
  auto r = storage::LogReader::FromBytes(log);
  ASSERT_TRUE(r.ok());
  ASSERT_TRUE((*r)->ReadHeader().ok());
  hdmap::v1::DriveLogFrame f;
  size_t frames = 0;
  while (true) {
    auto have = (*r)->Next(&f);
    ASSERT_TRUE(have.ok()) << have.status().ToString();
    if (!*have) break;
    ++frames;
  }
  EXPECT_EQ(frames, 3u);
  server::ExpectedLog e{"log-0001", "veh-7", "map-a", "", log.size()};
  server::LogStreamValidator v(storage::FrameLimits{}, 1u << 22, e);
  ASSERT_TRUE(v.Feed(log).ok());
  v.Commit();
  EXPECT_TRUE(v.complete());
  for (const auto& [name, text] : seeds.at("projector_yaml")) {
    EXPECT_TRUE(storage::ParseProjectorInfoYaml(text).ok())
        << name << ": " << storage::ParseProjectorInfoYaml(text).status().ToString();
  }
}

TEST(FuzzCorpus, EveryCommittedInputReplays) {
  for (const auto& [target, fn] : Targets()) {
    size_t n = 0;
    for (const auto& e : fs::directory_iterator(kCorpus / target)) {
      const std::string b = ReadAll(e.path());
      EXPECT_EQ(fn(reinterpret_cast<const uint8_t*>(b.data()), b.size()), 0) << e.path();
      ++n;
    }
    EXPECT_GE(n, 2u) << target;
    std::printf("[fuzz-corpus] %s: %zu inputs replayed\n", target.c_str(), n);
  }
}

}  // namespace
}  // namespace hdmap::fuzz
