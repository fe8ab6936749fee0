// Every RPC x every role (plus no token and an unknown token) against a real server: missing or
// unknown tokens are UNAUTHENTICATED, a role that may not call the RPC is PERMISSION_DENIED, and
// an allowed call succeeds. The expectation table is written out here, independently of the
// server's RoleAllows, so the two check each other (and docs/api.md's table).
#include <gtest/gtest.h>

#include <filesystem>

#include "service_fixtures.hpp"

namespace {

using hdmap::Status;
using hdmap::StatusCode;
namespace t = hdmap::testing;
namespace v1 = hdmap::v1;
using hdmap::client::MapClient;

struct RoleToken {
  const char* role;
  std::string token;
};

// Columns: vehicle, engineer, reader, admin.
struct Row {
  const char* rpc;
  bool vehicle, engineer, reader, admin;
  std::function<Status(MapClient&, int call)> call;
};

class AuthMatrix : public ::testing::Test {
 protected:
  void SetUp() override {
    config_ = t::TestConfig(dir_.path());
    std::filesystem::create_directories(config_.storage.root);
    hdmap::storage::EmbeddedStoreConfig sc;
    sc.root = config_.storage.root;
    auto stores = hdmap::storage::OpenEmbeddedStore(sc);
    ASSERT_TRUE(stores.ok()) << stores.status().ToString();
    stores_ = *stores;
    auto server = hdmap::server::MapServer::Start(config_, stores_);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    auto admin = t::ClientAs(server_->port(), t::kAdminToken);
    ASSERT_TRUE(admin->CreateMap(t::MapRequest("city")).ok());
    ASSERT_TRUE(admin->ImportBaseMap("city", "base", false, {t::ExactBlob(t::MakeTile({0, 0}, 1), "city")}).ok());
    // A finished job of veh-7 (WatchJob ends at once) and a committed upload of veh-7.
    auto job = stores_.jobs->Enqueue("city", "done-log", "veh-7");
    ASSERT_TRUE(job.ok());
    finished_job_ = job->job_id;
    auto leased = stores_.jobs->Lease("w", 60000);
    ASSERT_TRUE(leased.ok() && leased->has_value());
    ASSERT_TRUE(stores_.jobs->Finish(finished_job_, "w", hdmap::storage::JobState::kSucceeded, "", "").ok());
    const std::string log = dir_.path() + "/seed.hdlog";
    t::WriteDriveLog(log, t::LogHeader("seed-log", "veh-7", "city"), 2, 50);
    auto up = t::ClientAs(server_->port(), t::kVehicleToken)->UploadLog(log);
    ASSERT_TRUE(up.ok()) << up.status().ToString();
    upload_id_ = up->upload_id;
    // A commit with a tile and a report of regions r-0 .. r-9 to review.
    hdmap::storage::JobCommit c;
    c.map_id = "city";
    c.job_id = "job-report";
    c.tiles.push_back(t::TileWriteOf(t::MakeTile({0, 0}, 2), "city"));
    hdmap::storage::ChangeReport rep;
    rep.map_id = "city";
    rep.job_id = "job-report";
    for (int i = 0; i < 10; ++i) {
      hdmap::storage::ChangeRegion r;
      r.region_id = "r-" + std::to_string(i);
      r.map_id = "city";
      r.bbox_min = {1, 1, 0};
      r.bbox_max = {2, 2, 1};
      r.confidence = 0.7;
      r.tiles = {{0, 0}};
      rep.regions.push_back(r);
    }
    c.report = rep;
    ASSERT_TRUE(stores_.tiles->CommitJob(c).ok());
  }
  void TearDown() override {
    if (server_) server_->Shutdown();
  }

  std::vector<Row> Rows() {
    auto log_for = [this](int call) {
      const std::string path = dir_.path() + "/up" + std::to_string(call) + ".hdlog";
      t::WriteDriveLog(path, t::LogHeader("log-" + std::to_string(call), "veh-7", "city"), 2, 50);
      return path;
    };
    return {
        {"CreateMap", false, false, false, true,
         [](MapClient& c, int i) { return c.CreateMap(t::MapRequest("m-" + std::to_string(i))).status(); }},
        {"GetMapInfo", false, true, true, true, [](MapClient& c, int) { return c.GetMapInfo("city").status(); }},
        {"ListMaps", false, true, true, true, [](MapClient& c, int) { return c.ListMaps().status(); }},
        {"UpdateMapSettings", false, false, false, true,
         [](MapClient& c, int) {
           v1::MapSettings s;
           s.set_confirmations_k(2);
           return c.UpdateMapSettings("city", s).status();
         }},
        {"ImportBaseMap", false, false, false, true,
         [](MapClient& c, int i) {
           return c
               .ImportBaseMap("city", "imp-" + std::to_string(i), false, {t::ExactBlob(t::MakeTile({2, 2}, 3), "city")})
               .status();
         }},
        {"UploadDriveLog", true, false, false, true,
         [log_for](MapClient& c, int i) { return c.UploadLog(log_for(i)).status(); }},
        {"GetUpload", true, true, false, true, [this](MapClient& c, int) { return c.GetUpload(upload_id_).status(); }},
        {"GetJob", true, true, false, true, [this](MapClient& c, int) { return c.GetJob(finished_job_).status(); }},
        {"ListJobs", true, true, false, true, [](MapClient& c, int) { return c.ListJobs({}).status(); }},
        {"WatchJob", true, true, false, true,
         [this](MapClient& c, int) { return c.WatchJob(finished_job_, [](const v1::Job&) { return true; }); }},
        {"CancelJob", false, true, false, true,
         [this](MapClient& c, int i) {
           auto j = stores_.jobs->Enqueue("city", "cancel-" + std::to_string(i), "veh-7");
           if (!j.ok()) return j.status();
           return c.CancelJob(j->job_id).status();
         }},
        {"ListTiles", false, true, true, true,
         [](MapClient& c, int) {
           v1::ListTilesRequest r;
           r.set_map_id("city");
           return c.ListTiles(r).status();
         }},
        {"GetTile", false, true, true, true,
         [](MapClient& c, int) {
           v1::GetTileRequest r;
           r.set_map_id("city");
           return c.GetTile(r).status();
         }},
        {"FetchUpdatedTiles", false, true, true, true,
         [](MapClient& c, int) {
           v1::FetchUpdatedTilesRequest r;
           r.set_map_id("city");
           return c.FetchUpdatedTiles(r, [](v1::TileUpdate&) { return Status::Ok(); }).status();
         }},
        {"WatchTiles", false, true, true, true,
         [](MapClient& c, int) {
           v1::WatchTilesRequest r;
           r.set_map_id("city");
           r.set_since_map_version(1);
           return c.WatchTiles(r, [](const v1::TileEvent&) { return false; });
         }},
        {"ListChangeReports", false, true, true, true,
         [](MapClient& c, int) {
           v1::ListChangeReportsRequest r;
           r.set_map_id("city");
           return c.ListChangeReports(r).status();
         }},
        {"GetChangeReport", false, true, true, true,
         [](MapClient& c, int) {
           v1::GetChangeReportRequest r;
           r.set_map_id("city");
           r.set_region_id("r-0");
           return c.GetChangeReport(r).status();
         }},
        {"ReviewChange", false, true, false, true,
         [](MapClient& c, int i) {
           v1::ReviewChangeRequest r;
           r.set_map_id("city");
           r.set_region_id("r-" + std::to_string(i % 10));
           r.set_decision(v1::REVIEW_ACCEPT);
           return c.ReviewChange(r).status();
         }},
        {"RevertJob", false, true, false, true,
         [](MapClient& c, int) { return c.RevertJob("city", "job-report").status(); }},
    };
  }

  t::TempDir dir_;
  hdmap::server::ServerConfig config_;
  hdmap::storage::Stores stores_;
  std::unique_ptr<hdmap::server::MapServer> server_;
  std::string finished_job_, upload_id_;
};

TEST_F(AuthMatrix, EveryRpcTimesEveryRole) {
  const RoleToken callers[] = {{"none", ""},
                               {"unknown", "not-a-token"},
                               {"vehicle", t::kVehicleToken},
                               {"engineer", t::kEngineerToken},
                               {"reader", t::kReaderToken},
                               {"admin", t::kAdminToken}};
  const auto rows = Rows();
  ASSERT_EQ(rows.size(), static_cast<size_t>(hdmap::server::kNumRpcs)) << "one row per RPC that needs a token";
  int call = 0, checked = 0;
  for (const auto& row : rows) {
    for (const auto& caller : callers) {
      auto client = t::ClientAs(server_->port(), caller.token);
      const Status s = row.call(*client, call++);
      const std::string role = caller.role;
      const bool allowed = (role == "vehicle" && row.vehicle) || (role == "engineer" && row.engineer) ||
                           (role == "reader" && row.reader) || (role == "admin" && row.admin);
      if (role == "none" || role == "unknown") {
        EXPECT_EQ(s.code(), StatusCode::kUnauthenticated) << row.rpc << " as " << role << ": " << s.ToString();
      } else if (allowed) {
        EXPECT_TRUE(s.ok()) << row.rpc << " as " << role << ": " << s.ToString();
      } else {
        EXPECT_EQ(s.code(), StatusCode::kPermissionDenied) << row.rpc << " as " << role << ": " << s.ToString();
      }
      // The server's own table agrees with this one.
      if (role != "none" && role != "unknown") {
        const auto r = *hdmap::server::ParseRole(role);
        EXPECT_EQ(hdmap::server::RoleAllows(r, static_cast<hdmap::server::Rpc>(&row - rows.data())), allowed)
            << row.rpc << " " << role;
      }
      ++checked;
    }
  }
  EXPECT_EQ(checked, hdmap::server::kNumRpcs * 6);
  // GetServerInfo needs no token.
  EXPECT_TRUE(t::ClientAs(server_->port(), "")->GetServerInfo().ok());
}

TEST_F(AuthMatrix, VehicleOwnershipIsEnforced) {
  auto other = t::ClientAs(server_->port(), t::kVehicle2Token);
  EXPECT_EQ(other->GetJob(finished_job_).status().code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(other->GetUpload(upload_id_).status().code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(other->WatchJob(finished_job_, [](const v1::Job&) { return true; }).code(), StatusCode::kPermissionDenied);
  v1::ListJobsRequest r;
  r.set_vehicle_id("veh-7");
  EXPECT_EQ(other->ListJobs(r).status().code(), StatusCode::kPermissionDenied);
  const std::string log = dir_.path() + "/mine.hdlog";
  t::WriteDriveLog(log, t::LogHeader("not-yours", "veh-7", "city"), 2, 50);
  EXPECT_EQ(other->UploadLog(log).status().code(), StatusCode::kPermissionDenied);
}

}  // namespace
