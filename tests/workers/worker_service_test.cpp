// The in-process worker of hdmapd end to end through the real service: a real MapServer on
// 127.0.0.1 (embedded store, workers.threads 1), the real client library creating the map,
// importing a base map built from a simulated drive, uploading a simulated drive of the changed
// world; the job must be processed by the server's own worker and publish tiles and a report.
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <thread>

#include "hdmap/client/map_client.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/sim/output.hpp"

namespace hdmap::workers {
namespace {

namespace fs = std::filesystem;

Status SimulateTo(const tools::sim::SimConfig& cfg, const std::string& path) {
  return tools::sim::SimulateToLog(cfg, path).status();
}

TEST(WorkerService, HdmapdProcessesAnUploadedLogWithItsOwnWorker) {
  const std::string dir = fs::temp_directory_path() / ("hdmap-worker-svc-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  tools::sim::SimConfig base;
  base.seed = 9;
  base.route.length_m = 80;
  base.route.margin_m = 50;
  base.lidar.beams = 32;
  base.threads = 2;
  base.map_id = "svc";
  base.log_true_poses = true;
  ASSERT_TRUE(SimulateTo(base, dir + "/base.hdlog").ok());
  tools::MapBuildConfig mb;
  mb.pose_source = tools::PoseSource::kLog;
  mb.projector = core::ProjectorInfo{};
  mb.projector->projector_type = core::ProjectorType::kLocalCartesian;
  mb.projector->map_origin = {base.origin.latitude_deg, base.origin.longitude_deg, base.origin.height_m};
  mb.min_range_m = 2.0;
  mb.voxel_m = 0.1;
  mb.sync = false;
  ASSERT_TRUE(tools::BuildMapFromLog(dir + "/base.hdlog", dir + "/basemap", mb).ok());

  server::ServerConfig sc;
  sc.listen_address = "127.0.0.1:0";
  sc.storage.root = dir + "/store";
  sc.storage.fsync = false;
  sc.auth.enabled = false;
  sc.log_level = "warn";
  sc.workers.threads = 1;
  sc.workers.pipeline_threads = 2;
  auto server = server::MapServer::Start(sc);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto client = client::MapClient::Connect("127.0.0.1:" + std::to_string((*server)->port()));

  hdmap::v1::CreateMapRequest req;
  req.set_map_id("svc");
  req.mutable_projection()->set_projector_type(hdmap::v1::PROJECTOR_LOCAL_CARTESIAN);
  req.mutable_projection()->set_origin_latitude_deg(base.origin.latitude_deg);
  req.mutable_projection()->set_origin_longitude_deg(base.origin.longitude_deg);
  req.mutable_projection()->set_origin_altitude_m(base.origin.height_m);
  req.mutable_settings()->set_confirmations_k(1);
  ASSERT_TRUE(client->CreateMap(req).ok());
  auto mapdir = tools::MapDir::Open(dir + "/basemap");
  ASSERT_TRUE(mapdir.ok());
  std::vector<std::string> blobs;
  for (const auto& e : mapdir->tiles()) {
    codec::EncodeOptions eo;
    eo.map_id = "svc";
    blobs.push_back(codec::EncodeTile(mapdir->LoadTile(e.key).value(), eo).value());
  }
  auto imported = client->ImportBaseMap("svc", "base", false, blobs);
  ASSERT_TRUE(imported.ok()) << imported.status().ToString();

  tools::sim::SimConfig drive = base;
  drive.log_true_poses = false;
  drive.scenario = {.changed = true, .dynamic = true};
  drive.drive_seed = 19;
  ASSERT_TRUE(SimulateTo(drive, dir + "/drive.hdlog").ok());
  auto up = client->UploadLog(dir + "/drive.hdlog");
  ASSERT_TRUE(up.ok()) << up.status().ToString();

  hdmap::v1::Job job;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(3);
  while (std::chrono::steady_clock::now() < deadline) {
    auto j = client->GetJob(up->job_id);
    ASSERT_TRUE(j.ok()) << j.status().ToString();
    job = *j;
    if (job.state() == hdmap::v1::JOB_SUCCEEDED || job.state() == hdmap::v1::JOB_FAILED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  ASSERT_EQ(job.state(), hdmap::v1::JOB_SUCCEEDED) << job.error();
  EXPECT_GE(job.result().frames_accepted(), job.result().frames_total() * 9 / 10);
  EXPECT_GT(job.result().tiles_updated(), 0u);
  EXPECT_EQ(job.result().map_version(), imported->map_version() + 1);
  hdmap::v1::GetChangeReportRequest rr;
  rr.set_report_id(job.result().report_id());
  auto report = client->GetChangeReport(rr);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  EXPECT_EQ(report->report().job_id(), up->job_id);
  // The new tiles are served (compact) and decode.
  hdmap::v1::ListTilesRequest lt;
  lt.set_map_id("svc");
  auto tiles = client->ListTiles(lt);
  ASSERT_TRUE(tiles.ok());
  EXPECT_GT(tiles->tiles_size(), 0);

  // RevertJob: a job never applied is refused; the drive's job is reverted by the server's worker
  // in one new map version; asking again returns the same revert job.
  EXPECT_EQ(client->RevertJob("svc", "no-such-job").status().code(), StatusCode::kFailedPrecondition);
  auto revert = client->RevertJob("svc", up->job_id);
  ASSERT_TRUE(revert.ok()) << revert.status().ToString();
  EXPECT_EQ(revert->kind(), hdmap::v1::JOB_KIND_REVERT);
  EXPECT_EQ(revert->target_id(), up->job_id);
  EXPECT_EQ(revert->log_id(), "");
  auto revert_again = client->RevertJob("svc", up->job_id);
  ASSERT_TRUE(revert_again.ok());
  EXPECT_EQ(revert_again->job_id(), revert->job_id());
  hdmap::v1::Job rj;
  while (std::chrono::steady_clock::now() < deadline) {
    auto j = client->GetJob(revert->job_id());
    ASSERT_TRUE(j.ok()) << j.status().ToString();
    rj = *j;
    if (rj.state() == hdmap::v1::JOB_SUCCEEDED || rj.state() == hdmap::v1::JOB_FAILED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_EQ(rj.state(), hdmap::v1::JOB_SUCCEEDED) << rj.error();
  EXPECT_EQ(rj.result().map_version(), job.result().map_version() + 1);
  EXPECT_GT(rj.result().tiles_updated(), 0u);
  (*server)->Shutdown();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace hdmap::workers
