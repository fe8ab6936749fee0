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
  const std::string shot = std::string(HDMAP_BINARY_DIR) + "/review-page.png";
  const std::string cmd =
      "cd '" + web_dir + "' && HDMAP_URL=http://127.0.0.1:" + std::to_string(svc.server->http_port()) +
      "/ HDMAP_ENGINEER_TOKEN='" + testing::kEngineerToken + "' HDMAP_READER_TOKEN='" + testing::kReaderToken +
      "' HDMAP_REGIONS=" + std::to_string(regions->size()) + " HDMAP_JOB='" + up->job_id + "' HDMAP_COMMENT='" +
      comment + "' HDMAP_SCREENSHOT='" + shot + "' timeout 120 node review_page.mjs";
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
  svc.server->Shutdown();
  fs::remove_all(svc.dir);
  fs::remove(tokens);
}

}  // namespace
}  // namespace hdmap
