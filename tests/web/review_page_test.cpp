// The review page end to end in a real browser: hdmapd (auth on, review policy, one in-process
// worker, the HTTP port on 127.0.0.1:0) with a base map built from a simulated drive; a simulated
// drive of the changed world is uploaded by a vehicle and processed; then review_page.mjs drives
// Debian's headless Chromium through the page as an engineer and a reader (login, list and map
// in step, tile rasters, keyboard review with a comment, a shared link, filters, GeoJSON, jobs,
// an expired session). Afterwards the review is checked where it lives: in the store, over gRPC.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "hdmap/core/geometry/voxel_key.hpp"
#include "server/service_fixtures.hpp"
#include "testing/sim_service.hpp"

namespace hdmap {
namespace {

namespace fs = std::filesystem;

// Runs `cmd` through the shell; returns its exit status and stdout+stderr.
std::pair<int, std::string> RunShell(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return {-1, "popen failed"};
  std::array<char, 4096> buf;
  while (size_t n = fread(buf.data(), 1, buf.size(), p)) out.append(buf.data(), n);
  const int rc = ::pclose(p);
  return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, out};
}

TEST(ReviewPage, AnEngineerReviewsAProcessedDriveInHeadlessChromium) {
  const std::string web_dir = HDMAP_WEB_TEST_DIR;
  ASSERT_TRUE(fs::exists(web_dir + "/node_modules/playwright-core"))
      << "playwright-core is not installed: run deploy/install-deps.sh (it runs npm ci in tests/web)";
  ASSERT_TRUE(fs::exists("/usr/bin/chromium")) << "Chromium is not installed: run deploy/install-deps.sh";

  testing::Service svc;
  testing::SimServiceOptions o;
  o.token = testing::kAdminToken;
  o.review_policy = v1::REVIEW_POLICY_REVIEW;
  const std::string tokens = fs::temp_directory_path() / ("hdmap-web-tokens-" + std::to_string(::getpid()) + ".yaml");
  testing::WriteText(tokens, testing::TokensYaml());
  o.tweak = [&](server::ServerConfig& c) {
    c.auth.enabled = true;
    c.auth.tokens_file = tokens;
    c.http.listen = "127.0.0.1:0";
  };
  ASSERT_NO_FATAL_FAILURE(testing::StartService("review-page", o, &svc));
  // The simulator's log names its own vehicle; an admin token may upload for any.
  auto up = svc.client->UploadLog(svc.drive_log);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  const v1::Job job = testing::WaitForJob(*svc.client, up->job_id, std::chrono::minutes(3));
  ASSERT_EQ(job.state(), v1::JOB_SUCCEEDED) << job.error();
  v1::ListChangeReportsRequest lc;
  lc.set_map_id("svc");
  auto regions = svc.client->ListChangeReports(lc);
  ASSERT_TRUE(regions.ok()) << regions.status().ToString();
  ASSERT_GE(regions->size(), 2u) << "the changed world's drive gives regions to review";

  const std::string comment = "checked against the survey, web test " + std::to_string(::getpid());
  const std::string shots = std::string(HDMAP_BINARY_DIR) + "/screenshots";  // docs/images has copies
  fs::create_directories(shots);
  const std::string cmd =
      "cd '" + web_dir + "' && HDMAP_URL=http://127.0.0.1:" + std::to_string(svc.server->http_port()) +
      "/ HDMAP_ENGINEER_TOKEN='" + testing::kEngineerToken + "' HDMAP_READER_TOKEN='" + testing::kReaderToken +
      "' HDMAP_REGIONS=" + std::to_string(regions->size()) + " HDMAP_JOB='" + up->job_id + "' HDMAP_COMMENT='" +
      comment + "' HDMAP_SCREENSHOTS='" + shots + "' timeout 120 node review_page.mjs";
  const auto [rc, out] = RunShell(cmd);
  std::cout << out;
  ASSERT_EQ(rc, 0) << "review_page.mjs failed";
  EXPECT_NE(out.find("review page: all steps passed"), std::string::npos);

  // The browser's review is the store's: exactly one region accepted, by alice, with the comment;
  // under the review policy an accepted confirmed region gets an apply job.
  auto after = svc.client->ListChangeReports(lc);
  ASSERT_TRUE(after.ok());
  int accepted = 0;
  for (const auto& r : *after) {
    if (r.review() != v1::REVIEW_ACCEPTED) continue;
    ++accepted;
    EXPECT_EQ(r.reviewer(), "alice");
    EXPECT_EQ(r.review_comment(), comment);
  }
  EXPECT_EQ(accepted, 1);
  v1::ListJobsRequest lj;
  lj.set_map_id("svc");
  auto jobs = svc.client->ListJobs(lj);
  ASSERT_TRUE(jobs.ok()) << jobs.status().ToString();
  int applied = 0;
  for (const auto& j : *jobs) {
    if (j.kind() != v1::JOB_KIND_REVIEW_APPLY) continue;
    ++applied;
    EXPECT_EQ(j.state(), v1::JOB_SUCCEEDED) << j.error();
  }
  EXPECT_EQ(applied, 1) << "the accepted region's apply job, which the page watched publish";

  const v1::ChangeRegion* removed = nullptr;
  for (const auto& r : *after) {
    if (r.review() == v1::REVIEW_ACCEPTED) removed = &r;
  }
  ASSERT_NE(removed, nullptr);
  ASSERT_EQ(removed->type(), v1::CHANGE_REMOVED);
  const std::string removed_id = removed->region_id();
  // The evidence the page drew: the drive supports the region, which holds cells and the held
  // points as decodable exact tiles, now applied.
  v1::GetChangeReportRequest ge;
  ge.set_map_id("svc");
  ge.set_region_id(removed_id);
  ge.set_include_evidence(true);
  ge.set_include_held_tiles(true);
  auto evidence = svc.client->GetChangeReport(ge);
  ASSERT_TRUE(evidence.ok()) << evidence.status().ToString();
  const v1::RegionEvidence& ev = evidence->evidence();
  ASSERT_EQ(ev.supporting_log_ids_size(), 1);
  EXPECT_EQ(ev.supporting_log_ids(0), job.log_id());
  EXPECT_EQ(ev.contradicting_log_ids_size(), 0);
  EXPECT_GT(ev.cells_size(), 0);
  EXPECT_DOUBLE_EQ(ev.cell_size_m(), 0.5);
  EXPECT_TRUE(ev.applied());
  for (const auto& t : ev.held_tiles()) {
    auto decoded = codec::DecodeTile(t.exact_blob());
    ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
    EXPECT_EQ(decoded->tile.key().ix, t.key().ix());
  }

  // What the page showed before / after is what the published map holds: the accepted removed
  // region's surface above the ground (finest NDT layer, mean > 1 m up, in its box) shrinks. Only
  // the cells the drive saw through are removed (docs/workers.md): measured 147k -> 73k points.

  auto above_ground = [&](uint64_t at_version) {
    v1::ListTilesRequest lt;
    lt.set_map_id("svc");
    lt.set_at_map_version(at_version);
    auto* b = lt.mutable_region()->mutable_map_box();
    b->set_min_x(removed->bbox_min().x());
    b->set_min_y(removed->bbox_min().y());
    b->set_max_x(removed->bbox_max().x());
    b->set_max_y(removed->bbox_max().y());
    auto tiles = svc.client->ListTiles(lt);
    EXPECT_TRUE(tiles.ok()) << tiles.status().ToString();
    uint64_t points = 0;
    for (const auto& t : tiles->tiles()) {
      if (t.deleted()) continue;
      v1::GetTileRequest gt;
      gt.set_map_id("svc");
      *gt.mutable_key() = t.key();
      gt.set_version(t.version());
      auto blob = svc.client->GetTile(gt);
      EXPECT_TRUE(blob.ok()) << blob.status().ToString();
      auto tile = codec::DecodeTile(blob->blob());
      EXPECT_TRUE(tile.ok());
      const size_t finest = tile->tile.num_layers() - 1;
      const double res = tile->tile.config().ndt_resolutions[finest];
      for (const auto& kc : tile->tile.SortedCells(finest)) {
        const core::Vec3 mean = core::VoxelCentre(kc.key, res) + kc.stats.Mean();
        if (mean.x() < removed->bbox_min().x() || mean.x() > removed->bbox_max().x() ||
            mean.y() < removed->bbox_min().y() || mean.y() > removed->bbox_max().y() || mean.z() < 1.0) {
          continue;
        }
        points += kc.stats.count;
      }
    }
    return points;
  };
  const uint64_t base_points = above_ground(svc.base_version), now_points = above_ground(0);
  std::cout << "removed region " << removed->region_id() << ": " << base_points << " points above 1 m in the base map, "
            << now_points << " now\n";
  EXPECT_GT(base_points, 0u);
  EXPECT_LT(now_points, base_points * 3 / 4) << "an accepted removal takes the surface seen through out of the tiles";
  svc.server->Shutdown();
  fs::remove_all(svc.dir);
  fs::remove(tokens);
}

}  // namespace
}  // namespace hdmap
