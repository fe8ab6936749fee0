// hdmap-worker: runs the map's jobs (drive logs, review applies, reverts) from the shared job
// queue, in a process of its own, so that jobs scale apart from hdmapd (which then runs with
// workers.threads: 0). It reads the same strict YAML as hdmapd (--config; its `storage` and
// `workers` sections: docs/workers.md, "Worker processes"), leases up to workers.concurrency jobs
// at once, and logs one structured line per job event to stderr. SIGTERM/SIGINT drain it: each
// running job stops at its next progress report and is released to the queue (nothing of it was
// committed; another worker takes it at once), then it exits 0. Exit 2: bad config or store.
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/sinks/stdout_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include "hdmap/server/config.hpp"
#include "hdmap/version.hpp"
#include "hdmap/workers/worker.hpp"

namespace {
volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) { g_stop = 1; }

std::string HostName() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof(buf) - 1) != 0 || buf[0] == '\0') return "worker";
  std::string s(buf);
  for (char& c : s) {
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '.' && c != '_') c = '_';
  }
  return s;
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hdmap-worker: runs hdmap's jobs from the shared job queue"};
  std::string config_path, data_dir, worker_id, log_level;
  int concurrency = 0;
  app.add_option("--config", config_path, "YAML config file, as hdmapd's (its storage and workers sections)");
  app.add_option("--data-dir", data_dir, "store directory, overrides storage.root");
  app.add_option("--concurrency", concurrency, "jobs at once, overrides workers.concurrency")->check(CLI::Range(1, 64));
  app.add_option("--worker-id", worker_id, "lease owner prefix (default: host name and process id)");
  app.add_option("--log-level", log_level, "trace|debug|info|warn|error|off, overrides server.log_level");
  app.set_version_flag("--version", std::string("hdmap-worker ") + hdmap::kVersion);
  CLI11_PARSE(app, argc, argv);

  auto loaded = hdmap::server::LoadServerConfigWith(config_path, [&](hdmap::server::ServerConfig& c) {
    if (!data_dir.empty()) c.storage.root = data_dir;
    if (concurrency > 0) c.workers.concurrency = concurrency;
    if (!log_level.empty()) c.log_level = log_level;
  });
  if (!loaded.ok()) {
    std::fprintf(stderr, "hdmap-worker: %s\n", loaded.status().ToString().c_str());
    return 2;
  }
  const hdmap::server::ServerConfig& config = *loaded;
  if (config.storage.root.empty()) {
    std::fprintf(stderr, "hdmap-worker: no store: set storage.root or pass --data-dir\n");
    return 2;
  }
  auto log = std::make_shared<spdlog::logger>("hdmap-worker", std::make_shared<spdlog::sinks::stderr_sink_mt>());
  log->set_pattern("%Y-%m-%dT%H:%M:%S.%e%z level=%l %v");
  log->set_level(spdlog::level::from_str(config.log_level));
  log->flush_on(spdlog::level::info);

  auto store_config = hdmap::server::MakeStoreConfig(config);
  if (!store_config.ok()) {
    std::fprintf(stderr, "hdmap-worker: %s\n", store_config.status().ToString().c_str());
    return 2;
  }
  auto stores = hdmap::storage::OpenEmbeddedStore(*store_config);
  if (!stores.ok()) {
    std::fprintf(stderr, "hdmap-worker: %s\n", stores.status().ToString().c_str());
    return 2;
  }
  if (worker_id.empty()) worker_id = HostName() + "-" + std::to_string(::getpid());

  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  std::vector<std::unique_ptr<hdmap::workers::Worker>> pool;
  for (int i = 0; i < config.workers.concurrency; ++i) {
    hdmap::workers::WorkerConfig wc =
        hdmap::server::MakeWorkerConfig(config.workers, worker_id + "-" + std::to_string(i));
    wc.log_line = [log](const std::string& line) { log->info("{}", line); };
    pool.push_back(std::make_unique<hdmap::workers::Worker>(*stores, hdmap::workers::StoredProjector(), wc));
    pool.back()->Start();
  }
  log->info("event=worker_started worker={} concurrency={} store={} metadata={} lease_ms={} version={}", worker_id,
            config.workers.concurrency, config.storage.root, stores->metadata, config.workers.lease_ms,
            hdmap::kVersion);
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  log->info("event=worker_draining worker={}", worker_id);
  for (auto& w : pool) w->Stop();  // each releases its running job
  log->info("event=worker_stopped worker={}", worker_id);
  return 0;
}
