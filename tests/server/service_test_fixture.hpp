// The service tests' fixture: a real server on 127.0.0.1:0 over the real embedded store in a temp
// dir, clients for every role, and the "city" map with its base tiles, an uploaded drive and a
// worker-like commit with two change regions (service_test.cpp, web_test.cpp).
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "service_fixtures.hpp"

namespace service_test {

using hdmap::StatusCode;
namespace t = hdmap::testing;
namespace v1 = hdmap::v1;
using hdmap::client::MapClient;

class ServiceTest : public ::testing::Test {
 protected:
  void SetUp() override { Start(); }
  void Start(const std::function<void(hdmap::server::ServerConfig&)>& tweak = nullptr) {
    config_ = t::TestConfig(dir_.path());
    if (tweak) tweak(config_);
    std::filesystem::create_directories(config_.storage.root);
    hdmap::storage::EmbeddedStoreConfig sc;
    sc.root = config_.storage.root;
    if (clock_) sc.clock_ns = clock_;
    auto stores = hdmap::storage::OpenEmbeddedStore(sc);
    ASSERT_TRUE(stores.ok()) << stores.status().ToString();
    stores_ = *stores;
    auto server = hdmap::server::MapServer::Start(config_, stores_);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
    admin_ = t::ClientAs(server_->port(), t::kAdminToken);
    engineer_ = t::ClientAs(server_->port(), t::kEngineerToken);
    reader_ = t::ClientAs(server_->port(), t::kReaderToken);
    vehicle_ = t::ClientAs(server_->port(), t::kVehicleToken);
  }
  void Stop() {
    if (server_) server_->Shutdown();
    server_.reset();
    stores_ = {};
  }
  void TearDown() override { Stop(); }

  void CreateMapWithBase(const std::string& map_id = "city") {
    auto m = admin_->CreateMap(t::MapRequest(map_id));
    ASSERT_TRUE(m.ok()) << m.status().ToString();
    std::vector<std::string> blobs;
    for (auto k : {hdmap::core::TileKey{0, 0}, {1, 0}, {0, 1}, {1, 1}}) {
      blobs.push_back(t::ExactBlob(t::MakeTile(k, 10 + k.ix * 2 + k.iy), "some-other-name"));
    }
    auto imp = admin_->ImportBaseMap(map_id, "base-1", false, blobs);
    ASSERT_TRUE(imp.ok()) << imp.status().ToString();
    ASSERT_EQ(imp->tiles_written(), 4u);
  }

  std::string LogPath(const std::string& name) { return dir_.path() + "/" + name + ".hdlog"; }

  // The four base tiles of "city" (0..1 × 0..1), and their exact blobs built under another map
  // name (the import re-encodes them).
  static std::vector<std::string> CityBaseBlobs(std::map<hdmap::core::TileKey, hdmap::core::Tile>* base) {
    std::vector<std::string> blobs;
    for (auto k : {hdmap::core::TileKey{0, 0}, {1, 0}, {0, 1}, {1, 1}}) {
      base->emplace(k, t::MakeTile(k, 100 + k.ix * 2 + k.iy));
      blobs.push_back(t::ExactBlob(base->at(k), "built-offline"));
    }
    return blobs;
  }

  // "city" with its base tiles imported (import id base-1); returns them.
  std::map<hdmap::core::TileKey, hdmap::core::Tile> CreateCityWithBase() {
    std::map<hdmap::core::TileKey, hdmap::core::Tile> base;
    EXPECT_TRUE(admin_->CreateMap(t::MapRequest("city")).ok());
    auto imp = admin_->ImportBaseMap("city", "base-1", false, CityBaseBlobs(&base));
    EXPECT_TRUE(imp.ok()) << imp.status().ToString();
    return base;
  }

  // A drive log of veh-7 for "city", uploaded; returns its job id.
  std::string UploadedJob(const std::string& log_id = "drive-1") {
    const std::string log = LogPath(log_id);
    t::WriteDriveLog(log, t::LogHeader(log_id, "veh-7", "city"), 5, 200);
    auto up = vehicle_->UploadLog(log);
    EXPECT_TRUE(up.ok()) << up.status().ToString();
    return up.ok() ? up->job_id : std::string();
  }

  // What a worker publishes for job `job_id`, through the store: tile (1, 0) changed, (1, 1)
  // deleted, and a change report with a confirmed added and a candidate removed region, in one
  // commit. Returns the new map version.
  uint64_t CommitJobWithTwoRegions(const std::string& job_id,
                                   const std::map<hdmap::core::TileKey, hdmap::core::Tile>& base) {
    hdmap::storage::JobCommit commit;
    commit.map_id = "city";
    commit.job_id = job_id;
    hdmap::core::Tile changed = base.at({1, 0});
    EXPECT_TRUE(changed.Merge(t::MakeTile({1, 0}, 999, 2000, job_id)).ok());
    commit.tiles.push_back(t::TileWriteOf(changed, "city"));
    hdmap::storage::TileWrite del;
    del.key = {1, 1};
    del.deleted = true;
    commit.tiles.push_back(del);
    hdmap::storage::ChangeReport report;
    report.map_id = "city";
    report.job_id = job_id;
    report.summary_json = R"({"regions": 2})";
    hdmap::storage::ChangeRegion added;
    added.region_id = "r-added";
    added.map_id = "city";
    added.type = hdmap::storage::ChangeType::kAdded;
    added.bbox_min = {40, 2, 0};
    added.bbox_max = {44, 6, 3};
    added.volume_m3 = 48;
    added.confidence = 0.9;
    added.centroid_lat_deg = 35.68122;
    added.centroid_lon_deg = 139.76756;
    added.tiles = {{1, 0}};
    added.supporting_frames = 12;
    added.supporting_logs = 1;
    added.state = hdmap::storage::RegionState::kConfirmed;
    added.job_ids = {job_id};
    added.first_seen_ns = added.last_seen_ns = t::kT0;
    hdmap::storage::ChangeRegion removed = added;
    removed.region_id = "r-removed";
    removed.type = hdmap::storage::ChangeType::kRemoved;
    removed.bbox_min = {5, 40, 0};
    removed.bbox_max = {7, 42, 2};
    removed.confidence = 0.5;
    removed.state = hdmap::storage::RegionState::kCandidate;
    report.regions = {added, removed};
    commit.report = report;
    auto mv = stores_.tiles->CommitJob(commit);
    EXPECT_TRUE(mv.ok()) << mv.status().ToString();
    return mv.ok() ? *mv : 0;
  }

  t::TempDir dir_;
  hdmap::server::ServerConfig config_;
  std::function<int64_t()> clock_;
  hdmap::storage::Stores stores_;
  std::unique_ptr<hdmap::server::MapServer> server_;
  std::unique_ptr<MapClient> admin_, engineer_, reader_, vehicle_;
};

}  // namespace service_test
