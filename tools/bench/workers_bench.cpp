// hdmap-bench workers: how jobs per hour scale with hdmap-worker processes, on one queue of short
// simulated drive logs over one map (embedded store, fsync off: a throwaway store):
//   - 1 process × 1 job at a time (workers.concurrency 1), one pipeline thread: the baseline;
//   - 2 processes × 1 job, one pipeline thread each;
//   - 1 process × 2 jobs at a time (concurrency 2), one pipeline thread each.
// Each configuration starts from the same store (the base map imported, the logs uploaded and
// their jobs queued) and runs the real hdmap-worker binary until every job has ended; reported:
// wall time, jobs per hour, the ratio to the baseline, and the peak RSS of the worker processes
// (VmHWM from /proc). Every job must succeed.
//
// With --rss-lengths-m L1,L2,...: the memory of one hdmap-worker on long logs instead. Per
// length, one drive of that length with a 64-beam LiDAR (~2.2 MB a frame: 460 m is ~1 GB) over a
// base map of the same route, run by one process (one job, two pipeline threads, a 64 MiB tile
// cache); reported: the log's size and frames, the time, the peak RSS, and its parts that are
// bounded by configuration (the tile cache, the frames in flight). A worker that streams its log
// has the same peak on every length.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/store_import.hpp"
#include "hdmap/tools/sim/output.hpp"

namespace hdmap::bench {
namespace {

namespace fs = std::filesystem;

struct WorkersOptions {
  int logs = 6;
  double length_m = 60;
  int beams = 32;
  std::string worker;  // the hdmap-worker binary
  bool json = false;
  std::vector<double> rss_lengths_m;  // the RSS mode (see the top)
};

constexpr uint64_t kRssTileCacheBytes = 64ull << 20;
constexpr int kRssPipelineThreads = 2;

// Peak resident set of a running process (kB), 0 when unreadable.
uint64_t PeakRssKb(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(f, line)) {
    if (line.rfind("VmHWM:", 0) == 0) return std::stoull(line.substr(6));
  }
  return 0;
}

// The store every configuration starts from: base map imported, `n` logs uploaded, jobs queued.
Status PrepareStore(const WorkersOptions& o, const std::string& dir, const std::string& root) {
  storage::EmbeddedStoreConfig sc;
  sc.root = root;
  sc.fsync = false;
  HDMAP_ASSIGN_OR_RETURN(storage::Stores stores, storage::OpenEmbeddedStore(sc));
  tools::StoreImportOptions io;
  io.map_id = "bench";
  HDMAP_RETURN_IF_ERROR(tools::ImportMapDirIntoStore(dir + "/basemap", stores, io).status());
  for (int i = 0; i < o.logs; ++i) {
    const std::string log = dir + "/drive-" + std::to_string(i) + ".hdlog";
    HDMAP_RETURN_IF_ERROR(
        tools::PutLogIntoStore(stores, log, "drive-" + std::to_string(i), "bench-car", "bench").status());
    HDMAP_RETURN_IF_ERROR(stores.jobs->Enqueue("bench", "drive-" + std::to_string(i), "bench-car").status());
  }
  return Status::Ok();
}

struct RunResult {
  std::string name;
  int processes = 0, concurrency = 0;
  double seconds = 0, jobs_per_hour = 0;
  uint64_t peak_rss_kb = 0;
  std::string error;
};

RunResult Run(const WorkersOptions& o, const std::string& dir, const std::string& name, int processes, int concurrency,
              int pipeline_threads = 1, const std::string& extra_worker_yaml = "") {
  RunResult r;
  r.name = name;
  r.processes = processes;
  r.concurrency = concurrency;
  const std::string root = dir + "/store-" + name;
  fs::remove_all(root);
  if (Status s = PrepareStore(o, dir, root); !s.ok()) {
    r.error = s.ToString();
    return r;
  }
  const std::string yaml = dir + "/worker-" + name + ".yaml";
  std::ofstream(yaml) << "server:\n  log_level: warn\nstorage:\n  root: " << root
                      << "\n  fsync: false\nworkers:\n  concurrency: " << concurrency
                      << "\n  pipeline_threads: " << pipeline_threads << "\n  heartbeat_ms: 500\n"
                      << extra_worker_yaml;
  storage::EmbeddedStoreConfig sc;
  sc.root = root;
  sc.fsync = false;
  auto stores = storage::OpenEmbeddedStore(sc);
  if (!stores.ok()) {
    r.error = stores.status().ToString();
    return r;
  }
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<pid_t> pids;
  for (int p = 0; p < processes; ++p) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      const std::string id = "w" + std::to_string(p);
      ::execl(o.worker.c_str(), o.worker.c_str(), "--config", yaml.c_str(), "--worker-id", id.c_str(), nullptr);
      std::_Exit(127);
    }
    pids.push_back(pid);
  }
  // Until every job has ended (or a deadline), sampling the workers' peak RSS.
  const auto deadline = t0 + std::chrono::minutes(30);
  while (std::chrono::steady_clock::now() < deadline) {
    for (pid_t pid : pids) r.peak_rss_kb = std::max(r.peak_rss_kb, PeakRssKb(pid));
    storage::JobFilter f;
    f.map_id = "bench";
    f.limit = 1000;
    auto jobs = stores->jobs->List(f);
    if (!jobs.ok()) {
      r.error = jobs.status().ToString();
      break;
    }
    int ended = 0, failed = 0;
    for (const auto& j : *jobs) {
      if (j.state == storage::JobState::kSucceeded) ++ended;
      if (j.state == storage::JobState::kFailed || j.state == storage::JobState::kCancelled) {
        ++ended;
        ++failed;
        if (r.error.empty()) r.error = "job " + j.job_id + " failed: " + j.error;
      }
    }
    if (ended == o.logs) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.jobs_per_hour = o.logs * 3600.0 / r.seconds;
  for (pid_t pid : pids) {
    r.peak_rss_kb = std::max(r.peak_rss_kb, PeakRssKb(pid));
    ::kill(pid, SIGTERM);
    int st = 0;
    ::waitpid(pid, &st, 0);
  }
  return r;
}

// In `dir`: basemap/ from a base drive with true poses over a route of `length_m`, and `logs`
// drives of the changed world (drive-<i>.hdlog) with `drive_beams`; `*frames`: the first drive's.
Status MakeMapAndDrives(const WorkersOptions& o, const std::string& dir, double length_m, int drive_beams,
                        uint64_t* frames = nullptr) {
  tools::sim::SimConfig base;
  base.seed = 9;
  base.route.length_m = length_m;
  base.route.margin_m = 40;
  base.lidar.beams = o.beams;
  base.threads = 2;
  base.map_id = "bench";
  base.log_true_poses = true;
  HDMAP_RETURN_IF_ERROR(tools::sim::SimulateToLog(base, dir + "/base.hdlog").status());
  tools::MapBuildConfig mb;
  mb.map_id = "bench";
  mb.pose_source = tools::PoseSource::kLog;
  mb.projector = core::ProjectorInfo{};
  mb.projector->projector_type = core::ProjectorType::kLocalCartesian;
  mb.projector->map_origin = {base.origin.latitude_deg, base.origin.longitude_deg, base.origin.height_m};
  mb.min_range_m = 2.0;
  mb.voxel_m = 0.1;
  mb.sync = false;
  HDMAP_RETURN_IF_ERROR(tools::BuildMapFromLog(dir + "/base.hdlog", dir + "/basemap", mb).status());
  fs::remove(dir + "/base.hdlog");
  for (int i = 0; i < o.logs; ++i) {
    tools::sim::SimConfig drive = base;
    drive.log_true_poses = false;
    drive.lidar.beams = drive_beams;
    drive.scenario = {.changed = true, .dynamic = true};
    drive.drive_seed = 200 + i;
    HDMAP_ASSIGN_OR_RETURN(auto summary,
                           tools::sim::SimulateToLog(drive, dir + "/drive-" + std::to_string(i) + ".hdlog"));
    if (i == 0 && frames != nullptr) *frames = summary.frames;
  }
  return Status::Ok();
}

int RunRss(WorkersOptions o) {
  o.logs = 1;
  int rc = 0;
  nlohmann::json out = nlohmann::json::array();
  for (double length : o.rss_lengths_m) {
    const ScratchDir scratch("hdmap-bench-workers-rss");
    const std::string dir = scratch.path().string();
    uint64_t frames = 0;
    if (Status s = MakeMapAndDrives(o, dir, length, 64, &frames); !s.ok()) {
      std::fprintf(stderr, "hdmap-bench workers: %s\n", s.ToString().c_str());
      return 1;
    }
    const std::string log = dir + "/drive-0.hdlog";
    const uint64_t log_bytes = fs::file_size(log);
    const RunResult r = Run(o, dir, "rss", 1, 1, kRssPipelineThreads,
                            "  tile_cache_bytes: " + std::to_string(kRssTileCacheBytes) + "\n");
    if (!r.error.empty()) rc = 1;
    const double frame_mb = frames > 0 ? log_bytes / 1048576.0 / frames : 0;
    const double in_flight_mb = 2 * kRssPipelineThreads * frame_mb;  // StreamFrames: 2 per thread
    out.push_back({{"length_m", length},
                   {"log_mb", log_bytes / 1048576.0},
                   {"frames", frames},
                   {"seconds", r.seconds},
                   {"peak_rss_mb", r.peak_rss_kb / 1024.0},
                   {"tile_cache_mb", kRssTileCacheBytes / 1048576.0},
                   {"frames_in_flight_mb", in_flight_mb},
                   {"error", r.error}});
    if (!o.json) {
      std::printf(
          "%.0f m drive, 64 beams: log %.0f MB, %llu frames, %.1f s; peak RSS %.0f MB (tile cache %.0f MB, frames in "
          "flight %.0f MB)%s%s\n",
          length, log_bytes / 1048576.0, static_cast<unsigned long long>(frames), r.seconds, r.peak_rss_kb / 1024.0,
          kRssTileCacheBytes / 1048576.0, in_flight_mb, r.error.empty() ? "" : "  ERROR: ", r.error.c_str());
    }
  }
  if (o.json) std::printf("%s\n", out.dump().c_str());
  return rc;
}

int RunWorkers(const WorkersOptions& o) {
  if (!o.rss_lengths_m.empty()) return RunRss(o);
  const ScratchDir scratch("hdmap-bench-workers");
  const std::string dir = scratch.path().string();
  // The map: a base drive with true poses; the queue: short drives of the changed world.
  if (Status s = MakeMapAndDrives(o, dir, o.length_m, o.beams); !s.ok()) {
    std::fprintf(stderr, "hdmap-bench workers: %s\n", s.ToString().c_str());
    return 1;
  }
  std::vector<RunResult> runs = {Run(o, dir, "1x1", 1, 1), Run(o, dir, "2x1", 2, 1), Run(o, dir, "1x2", 1, 2)};
  const RunResult& ref = runs.front();
  int rc = 0;
  nlohmann::json out = nlohmann::json::array();
  for (const RunResult& r : runs) {
    if (!r.error.empty()) rc = 1;
    out.push_back({{"config", r.name},
                   {"processes", r.processes},
                   {"jobs_at_once_per_process", r.concurrency},
                   {"seconds", r.seconds},
                   {"jobs_per_hour", r.jobs_per_hour},
                   {"ratio", r.jobs_per_hour / std::max(1e-9, ref.jobs_per_hour)},
                   {"peak_rss_mb", r.peak_rss_kb / 1024.0},
                   {"error", r.error}});
    if (!o.json) {
      std::printf(
          "%d process(es) x %d job(s) at once: %d jobs in %.1f s = %.0f jobs/h (%.2f x), peak RSS %.0f MB%s%s\n",
          r.processes, r.concurrency, o.logs, r.seconds, r.jobs_per_hour,
          r.jobs_per_hour / std::max(1e-9, ref.jobs_per_hour), r.peak_rss_kb / 1024.0,
          r.error.empty() ? "" : "  ERROR: ", r.error.c_str());
    }
  }
  if (o.json) std::printf("%s\n", out.dump().c_str());
  return rc;
}

}  // namespace
}  // namespace hdmap::bench

int main(int argc, char** argv) {
  hdmap::bench::WorkersOptions o;
  CLI::App app{"hdmap-bench workers: jobs per hour with 1 or 2 hdmap-worker processes on one queue"};
  app.add_option("--logs", o.logs, "short drive logs in the queue (default 6)");
  app.add_option("--length-m", o.length_m, "route length of each drive (default 60)");
  app.add_option("--beams", o.beams, "LiDAR beams (default 32)");
  app.add_option("--worker", o.worker, "the hdmap-worker binary (default: the build's)");
  app.add_option("--rss-lengths-m", o.rss_lengths_m,
                 "instead: peak RSS of one worker on one 64-beam drive per length (460 m is ~1 GB)")
      ->delimiter(',');
  app.add_flag("--json", o.json, "print one JSON array");
  CLI11_PARSE(app, argc, argv);
  if (o.worker.empty()) {
    const std::string self = argv[0];
    const size_t slash = self.rfind('/');
    o.worker = (slash == std::string::npos ? std::string() : self.substr(0, slash + 1)) + "../../workers/hdmap-worker";
  }
  return hdmap::bench::RunWorkers(o);
}
