// A real MapServer on 127.0.0.1 over a fresh embedded store (or PostgreSQL / S3), holding map
// "svc" imported from a base map built from a simulated drive (as `hdmapctl map build` does), and
// a simulated drive of the changed world over the same route (with moving actors), ready to
// upload. Used by the worker service tests and the review page's browser test.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "hdmap/client/map_client.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/server/config.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/sim/output.hpp"
#include "hdmap/v1/jobs.pb.h"
#include "hdmap/v1/maps.pb.h"

namespace hdmap::testing {

struct Service {
  std::string dir;
  std::unique_ptr<server::MapServer> server;
  std::unique_ptr<client::MapClient> client;  ///< with SimServiceOptions::token
  uint64_t base_version = 0;
  std::string drive_log;
};

struct SimServiceOptions {
  int threads = 1;           ///< in-process workers
  std::string database_url;  ///< metadata in PostgreSQL when set
  std::string s3_yaml;       ///< a `storage.s3` section's body, indented: tile blobs in that bucket
  std::string token;         ///< the client's token (an admin's, when the tweak enables auth)
  v1::ReviewPolicy review_policy = v1::REVIEW_POLICY_AUTO_MERGE;
  std::function<void(server::ServerConfig&)> tweak;  ///< last changes to the server's config
};

inline void StartService(const std::string& name, const SimServiceOptions& o, Service* svc) {
  namespace fs = std::filesystem;
  svc->dir = fs::temp_directory_path() / ("hdmap-" + name + "-" + std::to_string(::getpid()));
  const std::string& dir = svc->dir;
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
  ASSERT_TRUE(tools::sim::SimulateToLog(base, dir + "/base.hdlog").ok());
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
  sc.storage.database_url = o.database_url;
  if (!o.database_url.empty()) sc.storage.backend = server::StorageBackend::kPostgres;
  if (!o.s3_yaml.empty()) {
    auto parsed = server::ParseServerConfig("storage:\n  s3:\n" + o.s3_yaml);
    ASSERT_TRUE(parsed.ok()) << parsed.status().ToString();
    sc.storage.s3 = parsed->storage.s3;
  }
  sc.auth.enabled = false;
  sc.log_level = "warn";
  sc.workers.threads = o.threads;
  sc.workers.pipeline_threads = 2;
  if (o.tweak) o.tweak(sc);
  auto server = server::MapServer::Start(sc);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  svc->server = std::move(*server);
  client::ClientConfig cc;
  cc.token = o.token;
  svc->client = client::MapClient::Connect("127.0.0.1:" + std::to_string(svc->server->port()), cc);

  v1::CreateMapRequest req;
  req.set_map_id("svc");
  req.mutable_projection()->set_projector_type(v1::PROJECTOR_LOCAL_CARTESIAN);
  req.mutable_projection()->set_origin_latitude_deg(base.origin.latitude_deg);
  req.mutable_projection()->set_origin_longitude_deg(base.origin.longitude_deg);
  req.mutable_projection()->set_origin_altitude_m(base.origin.height_m);
  req.mutable_settings()->set_confirmations_k(1);
  req.mutable_settings()->set_review_policy(o.review_policy);
  auto created = svc->client->CreateMap(req);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  auto mapdir = tools::MapDir::Open(dir + "/basemap");
  ASSERT_TRUE(mapdir.ok());
  std::vector<std::string> blobs;
  for (const auto& e : mapdir->tiles()) {
    codec::EncodeOptions eo;
    eo.map_id = "svc";
    blobs.push_back(codec::EncodeTile(mapdir->LoadTile(e.key).value(), eo).value());
  }
  auto imported = svc->client->ImportBaseMap("svc", "base", false, blobs);
  ASSERT_TRUE(imported.ok()) << imported.status().ToString();
  svc->base_version = imported->map_version();

  tools::sim::SimConfig drive = base;
  drive.log_true_poses = false;
  drive.scenario = {.changed = true, .dynamic = true};
  drive.drive_seed = 19;
  svc->drive_log = dir + "/drive.hdlog";
  ASSERT_TRUE(tools::sim::SimulateToLog(drive, svc->drive_log).ok());
}

/// As above with the worker tests' usual options.
inline void StartService(const std::string& name, int threads, Service* svc, const std::string& database_url = "",
                         const std::string& s3_yaml = "") {
  SimServiceOptions o;
  o.threads = threads;
  o.database_url = database_url;
  o.s3_yaml = s3_yaml;
  StartService(name, o, svc);
}

/// Polls the job until it ends (or `until` says stop) or the deadline passes.
inline v1::Job WaitForJob(client::MapClient& c, const std::string& job_id, std::chrono::seconds timeout,
                          const std::function<bool(const v1::Job&)>& until = nullptr) {
  v1::Job job;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    auto j = c.GetJob(job_id);
    EXPECT_TRUE(j.ok()) << j.status().ToString();
    if (!j.ok()) break;
    job = *j;
    if (job.state() == v1::JOB_SUCCEEDED || job.state() == v1::JOB_FAILED) break;
    if (until && until(job)) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return job;
}

}  // namespace hdmap::testing
