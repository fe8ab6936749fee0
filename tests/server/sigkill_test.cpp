// SIGKILL the real hdmapd at seeded random moments while drive logs upload and base-map imports
// commit tiles; restart it on the same port each time. Checks: every acknowledged upload byte is
// still durable after the restart, interrupted uploads resume and finish byte-identical with one
// job per log, every import that was acknowledged is applied, and every tile decodes.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>

#include <atomic>
#include <mutex>
#include <random>
#include <thread>

#include "service_fixtures.hpp"
#include "testing/server_process.hpp"

namespace {

namespace t = hdmap::testing;
namespace v1 = hdmap::v1;

int FreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof(a));
  socklen_t len = sizeof(a);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  return ntohs(a.sin_port);
}

TEST(Sigkill, NothingAcknowledgedIsLost) {
  t::TempDir dir;
  t::WriteText(dir.path() + "/tokens.yaml", t::TokensYaml());
  const int port = FreePort();
  const std::string cfg = t::WriteText(
      dir.path() + "/hdmap.yaml",
      "server:\n  listen: 127.0.0.1:" + std::to_string(port) +
          "\n  log_level: warn\n  worker_threads: 4\nstorage:\n  root: store\nauth:\n  tokens_file: tokens.yaml\n"
          "uploads:\n  checkpoint_interval_bytes: 1048576\n");
  const std::string hdmapd = std::string(HDMAP_BINARY_DIR) + "/server/hdmapd";
  int starts = 0;
  auto start = [&] {
    std::unique_ptr<t::ServerProcess> p;
    for (int attempt = 0; attempt < 50; ++attempt) {  // the port may linger briefly after a kill
      p = std::make_unique<t::ServerProcess>(hdmapd, std::vector<std::string>{"--config", cfg},
                                             dir.path() + "/hdmapd-" + std::to_string(starts++) + ".log");
      if (p->port() == port) return p;
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ADD_FAILURE() << "hdmapd did not restart: " << p->Stderr();
    return p;
  };
  auto server = start();
  ASSERT_EQ(server->port(), port);
  auto admin = t::ClientAs(port, t::kAdminToken);
  ASSERT_TRUE(admin->CreateMap(t::MapRequest("city")).ok());

  constexpr int kLogs = 3;
  std::vector<std::string> logs;
  uint64_t total_bytes = 0;
  for (int i = 0; i < kLogs; ++i) {
    logs.push_back(dir.path() + "/log" + std::to_string(i) + ".hdlog");
    total_bytes +=
        t::WriteDriveLog(logs.back(), t::LogHeader("kill-log-" + std::to_string(i), "veh-7", "city"), 60, 3000, i + 1);
  }

  // What clients were told: the upload and its acknowledged offset; the imports acknowledged.
  std::mutex mu;
  std::string acked_upload;
  uint64_t acked_bytes = 0;
  uint64_t completed_bytes = 0;       // logs fully uploaded
  std::atomic<uint64_t> progress{0};  // completed_bytes + acked bytes of the current log
  std::vector<std::string> uploaded_jobs;
  std::set<std::string> imports_ok;
  std::atomic<bool> uploads_done{false};
  hdmap::Status upload_status;
  std::thread uploader([&] {
    hdmap::client::ClientConfig cc;
    cc.token = t::kVehicleToken;
    cc.deadline_ms = 3000;
    auto c = hdmap::client::MapClient::Connect("127.0.0.1:" + std::to_string(port), cc);
    for (const auto& log : logs) {
      hdmap::client::UploadOptions o;
      o.chunk_bytes = 64 << 10;
      o.window_bytes = 256 << 10;
      o.max_attempts = 200;
      o.initial_backoff_ms = 50;
      o.on_progress = [&](const hdmap::client::UploadProgress& p) {
        std::lock_guard<std::mutex> lock(mu);
        acked_upload = p.upload_id;
        acked_bytes = p.acked_bytes;
        progress.store(completed_bytes + p.acked_bytes);
      };
      auto r = c->UploadLog(log, o);
      if (!r.ok()) {
        upload_status = r.status();
        break;
      }
      std::lock_guard<std::mutex> lock(mu);
      uploaded_jobs.push_back(r->job_id);
      completed_bytes += r->bytes;
    }
    uploads_done.store(true);
  });
  std::thread importer([&] {
    auto c = t::ClientAs(port, t::kAdminToken, 3000);
    for (int i = 0; !uploads_done.load() && i < 400; ++i) {
      const std::string id = "imp-" + std::to_string(i);
      std::vector<std::string> blobs = {t::ExactBlob(t::MakeTile({i % 4, 0}, i), "city"),
                                        t::ExactBlob(t::MakeTile({i % 4, 1}, i + 1000), "city")};
      for (int attempt = 0; attempt < 100 && !uploads_done.load(); ++attempt) {
        auto r = c->ImportBaseMap("city", id, false, blobs);
        if (r.ok()) {
          std::lock_guard<std::mutex> lock(mu);
          imports_ok.insert(id);
          break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
      }
    }
  });

  // Kill points: seeded random positions in the combined upload (so the kills land mid-upload
  // whatever the machine's speed), each followed by a random extra delay of up to 30 ms.
  std::mt19937 rng(20261212);
  std::uniform_real_distribution<double> where(0.05, 0.9);
  std::uniform_int_distribution<int> jitter_ms(0, 30);
  constexpr int kKills = 6;
  std::vector<uint64_t> kill_at;
  for (int i = 0; i < kKills; ++i) kill_at.push_back(static_cast<uint64_t>(where(rng) * total_bytes));
  std::sort(kill_at.begin(), kill_at.end());
  int kills = 0, open_checks = 0;
  for (; kills < kKills && !uploads_done.load(); ++kills) {
    const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(120);
    while (progress.load() < kill_at[kills] && !uploads_done.load() && std::chrono::steady_clock::now() < give_up) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    if (uploads_done.load()) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(jitter_ms(rng)));
    std::string upload_before;
    uint64_t acked_before;
    std::set<std::string> imports_before;
    {
      std::lock_guard<std::mutex> lock(mu);
      upload_before = acked_upload;
      acked_before = acked_bytes;
      imports_before = imports_ok;
    }
    server->Kill();
    server = start();
    ASSERT_EQ(server->port(), port);
    auto eng = t::ClientAs(port, t::kEngineerToken);
    if (!upload_before.empty()) {
      auto u = eng->GetUpload(upload_before);
      ASSERT_TRUE(u.ok()) << u.status().ToString();
      if (u->state() == v1::UPLOAD_OPEN) {
        EXPECT_GE(u->durable_offset(), acked_before) << "kill " << kills << ": acknowledged bytes lost";
        if (acked_before > 0) ++open_checks;
      } else {
        EXPECT_EQ(u->state(), v1::UPLOAD_COMMITTED);
      }
    }
    hdmap::storage::EmbeddedStoreConfig sc;
    sc.root = dir.path() + "/store";
    auto stores = hdmap::storage::OpenEmbeddedStore(sc);
    ASSERT_TRUE(stores.ok()) << stores.status().ToString();
    for (const auto& id : imports_before) {
      auto applied = stores->tiles->IsJobApplied("city", "import-" + id);
      ASSERT_TRUE(applied.ok());
      EXPECT_TRUE(*applied) << "acknowledged import " << id << " lost at kill " << kills;
    }
  }
  uploader.join();
  importer.join();
  ASSERT_TRUE(upload_status.ok()) << upload_status.ToString();
  EXPECT_EQ(kills, kKills) << "the uploads finished before every kill point";
  EXPECT_GE(open_checks, kKills - 2) << "kills must land in the middle of uploads";
  ASSERT_EQ(uploaded_jobs.size(), static_cast<size_t>(kLogs));

  // Everything that was committed is intact.
  auto eng = t::ClientAs(port, t::kEngineerToken);
  v1::ListJobsRequest lj;
  lj.set_map_id("city");
  auto jobs = eng->ListJobs(lj);
  ASSERT_TRUE(jobs.ok());
  EXPECT_EQ(jobs->size(), static_cast<size_t>(kLogs)) << "one job per log";
  v1::FetchUpdatedTilesRequest fr;
  fr.set_map_id("city");
  fr.set_profile(v1::TILE_PROFILE_EXACT);
  int tiles = 0;
  auto reader = t::ClientAs(port, t::kReaderToken);
  auto wm = reader->FetchUpdatedTiles(fr, [&](v1::TileUpdate& u) {
    ++tiles;
    EXPECT_EQ(hdmap::codec::ContentHash(u.blob()), u.content_hash());
    return hdmap::codec::DecodeTile(u.blob()).status();
  });
  ASSERT_TRUE(wm.ok()) << wm.status().ToString();
  EXPECT_GT(tiles, 0);
  EXPECT_EQ(server->Terminate(), 0);
  hdmap::storage::EmbeddedStoreConfig sc;
  sc.root = dir.path() + "/store";
  auto stores = hdmap::storage::OpenEmbeddedStore(sc);
  ASSERT_TRUE(stores.ok());
  for (int i = 0; i < kLogs; ++i) {
    auto path = stores->logs->LogPath("kill-log-" + std::to_string(i));
    ASSERT_TRUE(path.ok()) << path.status().ToString();
    EXPECT_EQ(t::ReadFileBytes(*path), t::ReadFileBytes(logs[i])) << "log " << i << " is byte-identical";
  }
  std::printf("sigkill: %d kills (%d mid-upload), %zu imports acknowledged, %d tiles decoded\n", kills, open_checks,
              imports_ok.size(), tiles);
}

}  // namespace
