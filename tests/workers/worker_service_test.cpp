// Job workers end to end through the real service: a real MapServer on 127.0.0.1 (embedded
// store), the real client library creating the map, importing a base map built from a simulated
// drive, uploading a simulated drive of the changed world. The job is processed by the server's
// own worker (workers.threads 1), or, with workers.threads 0, by hdmap-worker processes over the
// same store (started as real processes; SIGTERM drains them).
#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <thread>

#include "hdmap/client/map_client.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/sim/output.hpp"
#include "testing/pg_database.hpp"
#include "testing/s3_server.hpp"
#include "testing/server_process.hpp"
#include "testing/sim_service.hpp"
#include "testing/tcp_proxy.hpp"

namespace hdmap::workers {
namespace {

namespace fs = std::filesystem;

using testing::Service;
using testing::StartService;
using testing::WaitForJob;

TEST(WorkerService, HdmapdProcessesAnUploadedLogWithItsOwnWorker) {
  Service svc;
  ASSERT_NO_FATAL_FAILURE(StartService("worker-svc", 1, &svc));
  const std::string& dir = svc.dir;
  client::MapClient* client = svc.client.get();
  auto up = client->UploadLog(svc.drive_log);
  ASSERT_TRUE(up.ok()) << up.status().ToString();

  const hdmap::v1::Job job = WaitForJob(*client, up->job_id, std::chrono::minutes(3));
  ASSERT_EQ(job.state(), hdmap::v1::JOB_SUCCEEDED) << job.error();
  EXPECT_GE(job.result().frames_accepted(), job.result().frames_total() * 9 / 10);
  EXPECT_GT(job.result().tiles_updated(), 0u);
  EXPECT_EQ(job.result().map_version(), svc.base_version + 1);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(3);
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
  svc.server->Shutdown();
  fs::remove_all(dir);
}

// hdmap-worker as a process of its own over the same store: hdmapd runs no workers
// (workers.threads 0), so the uploaded log's job waits until a worker process leases it.
std::string WriteWorkerConfig(const std::string& dir, const std::string& database_url = "",
                              const std::string& s3_yaml = "", int64_t lease_ms = 0) {
  const std::string path = dir + "/worker.yaml";
  std::ofstream out(path);
  out << "server:\n  log_level: info\nstorage:\n  root: store\n  fsync: false\n";
  if (!database_url.empty()) out << "  backend: postgres\n  database_url: \"" << database_url << "\"\n";
  if (!s3_yaml.empty()) out << "  s3:\n" << s3_yaml;
  out << "workers:\n  concurrency: 1\n  pipeline_threads: 2\n  heartbeat_ms: 200\n";
  if (lease_ms > 0) out << "  lease_ms: " << lease_ms << "\n";
  return path;
}

TEST(WorkerService, AWorkerProcessRunsTheJobsHdmapdLeavesQueuedAndLogsEachEvent) {
  Service svc;
  ASSERT_NO_FATAL_FAILURE(StartService("worker-proc", 0, &svc));
  auto up = svc.client->UploadLog(svc.drive_log);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  EXPECT_EQ(svc.client->GetJob(up->job_id)->state(), hdmap::v1::JOB_QUEUED);  // nobody to run it

  testing::ServerProcess worker(HDMAP_WORKER_BINARY, {"--config", WriteWorkerConfig(svc.dir)},
                                svc.dir + "/worker.stderr", /*print_port=*/false);
  const hdmap::v1::Job job = WaitForJob(*svc.client, up->job_id, std::chrono::minutes(3));
  ASSERT_EQ(job.state(), hdmap::v1::JOB_SUCCEEDED) << job.error() << "\n" << worker.Stderr();
  EXPECT_EQ(job.result().map_version(), svc.base_version + 1);
  EXPECT_GT(job.result().tiles_updated(), 0u);
  EXPECT_EQ(worker.Terminate(), 0);
  const std::string log = worker.Stderr();
  for (const std::string& want :
       std::vector<std::string>{"event=worker_started", "event=job_leased job=" + up->job_id, "kind=drive_log map=svc",
                                "event=stage_done job=" + up->job_id,
                                "stage=register ms=", "stage=change ms=", "event=job_succeeded job=" + up->job_id,
                                "map_version=" + std::to_string(svc.base_version + 1), "event=worker_stopped"}) {
    EXPECT_NE(log.find(want), std::string::npos) << want << " not in:\n" << log;
  }
  svc.server->Shutdown();
  fs::remove_all(svc.dir);
}

TEST(WorkerService, SigtermDrainsAWorkerProcessAndItsJobGoesBackToTheQueueForTheNext) {
  Service svc;
  ASSERT_NO_FATAL_FAILURE(StartService("worker-drain", 0, &svc));
  auto up = svc.client->UploadLog(svc.drive_log);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  const std::string config = WriteWorkerConfig(svc.dir);
  {
    testing::ServerProcess first(HDMAP_WORKER_BINARY, {"--config", config, "--worker-id", "first"},
                                 svc.dir + "/first.stderr", /*print_port=*/false);
    // Once it is into the job (past registration), stop it.
    const hdmap::v1::Job running = WaitForJob(*svc.client, up->job_id, std::chrono::minutes(2), [](const auto& j) {
      return j.state() == hdmap::v1::JOB_RUNNING && !j.progress().stage().empty() && j.progress().stage() != "register";
    });
    ASSERT_EQ(running.state(), hdmap::v1::JOB_RUNNING) << first.Stderr();
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(first.Terminate(), 0);
    EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(20));  // a stage, not the job
    const std::string log = first.Stderr();
    EXPECT_NE(log.find("event=job_released job=" + up->job_id + " worker=first-0"), std::string::npos) << log;
    EXPECT_NE(log.find("event=worker_stopped"), std::string::npos) << log;
    // Back in the queue at once, its lease not counted, nothing committed.
    auto j = svc.client->GetJob(up->job_id);
    ASSERT_TRUE(j.ok());
    EXPECT_EQ(j->state(), hdmap::v1::JOB_QUEUED);
    EXPECT_EQ(j->attempts(), 0u);
    auto info = svc.client->GetMapInfo("svc");
    ASSERT_TRUE(info.ok());
    EXPECT_EQ(info->map_version(), svc.base_version);
  }
  testing::ServerProcess second(HDMAP_WORKER_BINARY, {"--config", config, "--worker-id", "second"},
                                svc.dir + "/second.stderr", /*print_port=*/false);
  const hdmap::v1::Job job = WaitForJob(*svc.client, up->job_id, std::chrono::minutes(3));
  ASSERT_EQ(job.state(), hdmap::v1::JOB_SUCCEEDED) << job.error() << "\n" << second.Stderr();
  EXPECT_EQ(job.attempts(), 1u);
  EXPECT_EQ(job.result().map_version(), svc.base_version + 1);  // applied once
  EXPECT_EQ(second.Terminate(), 0);
  svc.server->Shutdown();
  fs::remove_all(svc.dir);
}

// The scale-out shape on one machine: metadata in PostgreSQL, tile blobs in S3 (Swift with
// s3api), two hdmapd replicas (this test's in-process server and an hdmapd process) and two
// hdmap-worker processes over them. An upload cut off from one replica resumes through the other;
// the first worker is killed
// (SIGKILL) mid-job, the second leases it when the lease expires and commits it once; both
// replicas serve the same map version, tiles and report; no tile blob is a file under the root.
TEST(WorkerService, TwoReplicasAndTwoWorkerProcessesShareOnePostgresStore) {
  ::hdmap::testing::PgDatabase db;
  const std::string secret_file =
      (fs::temp_directory_path() / ("hdmap-s3-secret-" + std::to_string(::getpid()))).string();
  std::ofstream(secret_file) << testing::S3ServerFile("secret_key") << "\n";
  const std::string s3_yaml = "    endpoint: \"" + testing::S3ServerFile("endpoint") + "\"\n    bucket: hdmap-e2e-" +
                              std::to_string(::getpid()) + "\n    create_bucket: true\n    access_key: \"" +
                              testing::S3ServerFile("access_key") + "\"\n    secret_key_file: \"" + secret_file +
                              "\"\n";
  Service svc;
  ASSERT_NO_FATAL_FAILURE(StartService("worker-pg", 0, &svc, db.url(), s3_yaml));
  const std::string replica_yaml = svc.dir + "/replica.yaml";
  {
    std::ofstream out(replica_yaml);
    out << "server:\n  listen: 127.0.0.1:0\n  log_level: warn\nstorage:\n  root: store\n  fsync: false\n"
           "  backend: postgres\n  database_url: \""
        << db.url() << "\"\n  s3:\n"
        << s3_yaml << "auth:\n  enabled: false\nworkers:\n  threads: 0\n";
  }
  testing::ServerProcess replica(std::string(HDMAP_BINARY_DIR) + "/server/hdmapd", {"--config", replica_yaml},
                                 svc.dir + "/replica.stderr");
  ASSERT_NE(replica.port(), 0) << replica.Stderr();
  auto other = client::MapClient::Connect("127.0.0.1:" + std::to_string(replica.port()));
  auto seen = other->GetMapInfo("svc");
  ASSERT_TRUE(seen.ok()) << seen.status().ToString();
  EXPECT_EQ(seen->map_version(), svc.base_version);  // the import through the first replica

  // The upload starts through the first replica, which becomes unreachable halfway (a proxy in
  // front of it goes down); the vehicle resumes it through the second from the durable offset.
  const uint64_t size = fs::file_size(svc.drive_log);
  ASSERT_GT(size, 1u << 20);
  ::hdmap::testing::TcpProxy to_a(svc.server->port());
  auto via_a = client::MapClient::Connect("127.0.0.1:" + std::to_string(to_a.port()));
  client::UploadOptions uo;
  uo.chunk_bytes = 64 << 10;
  uo.window_bytes = 256 << 10;
  uo.max_attempts = 2;
  uint64_t acked_on_a = 0;
  uo.on_progress = [&](const client::UploadProgress& p) {
    acked_on_a = std::max(acked_on_a, p.acked_bytes);
    if (p.acked_bytes >= size / 2) to_a.SetDown(true);
  };
  auto cut = via_a->UploadLog(svc.drive_log, uo);
  ASSERT_FALSE(cut.ok());
  EXPECT_EQ(cut.status().code(), StatusCode::kUnavailable) << cut.status().ToString();
  ASSERT_GE(acked_on_a, size / 2);
  ASSERT_LT(acked_on_a, size);
  uint64_t resumed_from = 0;
  client::UploadOptions ub;
  ub.chunk_bytes = 64 << 10;
  ub.on_progress = [&](const client::UploadProgress& p) { resumed_from = std::max(resumed_from, p.resumed_from); };
  auto up = other->UploadLog(svc.drive_log, ub);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  EXPECT_FALSE(up->duplicate);
  // The second replica went on near where the first stopped: at its last validation checkpoint,
  // which the first saved in the store when its stream ended (a frame before the durable offset
  // at most; docs/api.md "Resume").
  EXPECT_GT(resumed_from, size / 4);
  EXPECT_GE(resumed_from + (1u << 20), acked_on_a);
  EXPECT_LE(up->bytes_sent, size - resumed_from + (256u << 10));
  const std::string config = WriteWorkerConfig(svc.dir, db.url(), s3_yaml, /*lease_ms=*/2000);
  {
    // The first worker is killed (SIGKILL: no drain) in the middle of the job...
    testing::ServerProcess w1(HDMAP_WORKER_BINARY, {"--config", config, "--worker-id", "w1"}, svc.dir + "/w1.stderr",
                              /*print_port=*/false);
    const hdmap::v1::Job running = WaitForJob(*svc.client, up->job_id, std::chrono::minutes(2), [](const auto& j) {
      return j.state() == hdmap::v1::JOB_RUNNING && !j.progress().stage().empty() && j.progress().stage() != "register";
    });
    ASSERT_EQ(running.state(), hdmap::v1::JOB_RUNNING) << w1.Stderr();
    w1.Kill();
    auto info = other->GetMapInfo("svc");
    ASSERT_TRUE(info.ok());
    EXPECT_EQ(info->map_version(), svc.base_version);  // nothing committed
  }
  // ...the second leases it once the lease expires and finishes it: applied once.
  testing::ServerProcess w2(HDMAP_WORKER_BINARY, {"--config", config, "--worker-id", "w2"}, svc.dir + "/w2.stderr",
                            /*print_port=*/false);
  const hdmap::v1::Job job = WaitForJob(*svc.client, up->job_id, std::chrono::minutes(3));
  ASSERT_EQ(job.state(), hdmap::v1::JOB_SUCCEEDED) << job.error() << "\n" << w2.Stderr();
  EXPECT_EQ(job.attempts(), 2u);
  EXPECT_EQ(job.result().map_version(), svc.base_version + 1);
  EXPECT_GT(job.result().tiles_updated(), 0u);
  EXPECT_EQ(w2.Terminate(), 0);
  EXPECT_NE(w2.Stderr().find("event=job_succeeded job=" + up->job_id), std::string::npos) << w2.Stderr();

  for (client::MapClient* c : {svc.client.get(), other.get()}) {
    auto info = c->GetMapInfo("svc");
    ASSERT_TRUE(info.ok()) << info.status().ToString();
    EXPECT_EQ(info->map_version(), svc.base_version + 1);
    hdmap::v1::GetChangeReportRequest rr;
    rr.set_report_id(job.result().report_id());
    auto report = c->GetChangeReport(rr);
    ASSERT_TRUE(report.ok()) << report.status().ToString();
    EXPECT_EQ(report->report().job_id(), up->job_id);
  }
  hdmap::v1::ListTilesRequest lt;
  lt.set_map_id("svc");
  auto a = svc.client->ListTiles(lt);
  auto b = other->ListTiles(lt);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ(a->tiles_size(), b->tiles_size());
  for (int i = 0; i < a->tiles_size(); ++i) {
    EXPECT_EQ(a->tiles(i).compact_hash(), b->tiles(i).compact_hash());
    EXPECT_EQ(a->tiles(i).version(), b->tiles(i).version());
  }
  hdmap::v1::GetTileRequest gt;
  gt.set_map_id("svc");
  *gt.mutable_key() = a->tiles(0).key();
  auto blob = other->GetTile(gt);
  ASSERT_TRUE(blob.ok()) << blob.status().ToString();
  EXPECT_EQ(blob->info().compact_hash(), a->tiles(0).compact_hash());
  for (const auto& e : fs::recursive_directory_iterator(svc.dir + "/store/blobs")) {
    EXPECT_TRUE(e.is_directory()) << e.path() << ": tile blobs belong in the bucket";
  }
  svc.server->Shutdown();
  fs::remove_all(svc.dir);
  fs::remove(secret_file);
}

}  // namespace
}  // namespace hdmap::workers
