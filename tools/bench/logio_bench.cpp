// hdmap-bench logio: writes and reads back a drive log of a given size (default 1 GiB) with the
// streaming LogWriter / LogReader (storage/log) and reports write MB/s, read MB/s and peak RSS
// (goals, issue 5: read >= 500 MB/s, peak RSS < 200 MB). Frames resemble a 64-beam LiDAR at 10 Hz:
// GNSS fix + INS attitude + odometry + pose + N points with time offsets and labels.
// Write time covers Open to Close (fsync of the file and its directory included). Read time
// covers Open to the verified end of the log (every CRC checked, every frame parsed). By default
// the read is served from the page cache (the file was just written); --cold evicts the file
// first (posix_fadvise DONTNEED after the fsync), so the read goes to the disk.
#include <fcntl.h>
#include <sys/resource.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "hdmap/storage/log/log_writer.hpp"

namespace hdmap::bench {
namespace {

struct LogioOptions {
  double size_mb = 1024;  // MiB of log to write
  int points = 120000;    // points per frame (HDL-64E at 10 Hz: ~130k)
  std::string dir;        // base for the temp dir ("" = system temp dir)
  bool json = false;
  bool cold = false;
  bool unpack = false;    // UnpackLidarScan every frame while reading (timed)
  bool validate = false;  // ValidateFrame every frame while reading (timed)
  bool no_sync = false;
};

double PeakRssMb() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_maxrss) / 1024.0;  // Linux: kilobytes
}

// A temp dir removed on scope exit (also when the run fails).
struct ScopedDir {
  std::string path;
  ~ScopedDir() {
    if (path.empty()) return;
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
};

void SetIdentity(hdmap::v1::Transform* t, double x, double y, double z) {
  t->clear_m();
  const double m[16] = {1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1};
  for (double v : m) t->add_m(v);
}

constexpr int64_t kStartNs = 1700000000LL * 1000000000LL;

hdmap::v1::DriveLogHeader BenchHeader() {
  hdmap::v1::DriveLogHeader h;
  h.set_format_version(1);
  h.set_log_id("bench-logio");
  h.set_vehicle_id("bench");
  h.set_map_id("bench");
  h.set_start_time_ns(kStartNs);
  auto* s = h.add_sensors();
  s->set_id("lidar_top");
  s->set_model("synthetic-64");
  SetIdentity(s->mutable_t_vehicle_sensor(), 1.2, 0, 1.8);
  s->set_beams(64);
  s->set_rate_hz(10);
  SetIdentity(h.mutable_t_vehicle_gnss(), 0.3, 0, 1.9);
  h.set_local_frame("bench_world");
  h.set_source("hdmap-bench logio");
  return h;
}

// A spinning-LiDAR-like scan: 64 rings, ranges 2..80 m with noise, ring-and-azimuth time offsets.
hdmap::v1::DriveLogFrame TemplateFrame(int points, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> range(2.0f, 80.0f), noise(-0.02f, 0.02f);
  storage::LidarScan scan;
  scan.xyz.reserve(points);
  const int per_ring = std::max(1, points / 64);
  for (int i = 0; i < points; ++i) {
    const int ring = (i / per_ring) % 64;
    const float az = 6.2831853f * static_cast<float>(i % per_ring) / static_cast<float>(per_ring);
    const float el = (-24.9f + 0.42f * static_cast<float>(ring)) * 0.0174533f;
    const float r = range(rng);
    scan.xyz.emplace_back(r * std::cos(el) * std::cos(az) + noise(rng), r * std::cos(el) * std::sin(az) + noise(rng),
                          r * std::sin(el));
    scan.intensity.push_back(static_cast<float>(rng() % 256));
    scan.time_offset.push_back(0.1f * static_cast<float>(i % per_ring) / static_cast<float>(per_ring));
    scan.label.push_back(static_cast<uint8_t>(rng() % 3));
  }
  hdmap::v1::DriveLogFrame f;
  f.set_sensor_id("lidar_top");
  if (!storage::PackLidarScan(scan, f.mutable_points()).ok()) std::abort();  // sizes are consistent by construction
  auto* g = f.mutable_gnss();
  g->set_fix_type(hdmap::v1::GNSS_FIX_RTK_FIXED);
  for (int i = 0; i < 9; ++i) g->add_position_covariance(i % 4 == 0 ? 0.02 : 0.0);
  for (int i = 0; i < 9; ++i) f.mutable_ins()->add_orientation_covariance(i % 4 == 0 ? 1e-5 : 0.0);
  f.mutable_odometry()->set_speed_mps(10);
  return f;
}

// Per-frame fields of frame i (the point payload is one of a few templates).
void Stamp(hdmap::v1::DriveLogFrame* f, uint64_t i) {
  f->set_index(i);
  f->set_timestamp_ns(kStartNs + static_cast<int64_t>(i) * 100000000LL);
  f->mutable_gnss()->set_latitude_deg(48.1 + 1e-5 * static_cast<double>(i));
  f->mutable_gnss()->set_longitude_deg(11.5);
  f->mutable_gnss()->set_height_m(520);
  const double yaw = 0.001 * static_cast<double>(i);
  f->mutable_ins()->set_qw(std::cos(yaw / 2));
  f->mutable_ins()->set_qz(std::sin(yaw / 2));
  SetIdentity(f->mutable_t_local_vehicle(), static_cast<double>(i), 0, 0);
}

int RunLogio(const LogioOptions& o) {
  const double rss_at_start = PeakRssMb();  // the executable and its libraries (PCL, OpenVDB, ...)
  if (o.size_mb <= 0 || o.points <= 0) {
    std::fprintf(stderr, "hdmap-bench logio: --size-mb and --points must be positive\n");
    return 2;
  }
  const std::string base = o.dir.empty() ? std::filesystem::temp_directory_path().string() : o.dir;
  std::string tmpl = base + "/hdmap-bench-logio-XXXXXX";
  std::vector<char> name(tmpl.begin(), tmpl.end());
  name.push_back('\0');
  if (mkdtemp(name.data()) == nullptr) {
    std::perror(("hdmap-bench logio: mkdtemp " + tmpl).c_str());
    return 2;
  }
  ScopedDir dir{name.data()};
  const std::string path = dir.path + "/bench.hdlog";

  constexpr int kTemplates = 4;
  std::vector<hdmap::v1::DriveLogFrame> templates;
  for (int t = 0; t < kTemplates; ++t) templates.push_back(TemplateFrame(o.points, 1000 + t));
  const uint64_t target = static_cast<uint64_t>(o.size_mb * 1048576.0);

  // --- write ---
  storage::LogWriterConfig wc;
  wc.sync = !o.no_sync;
  uint64_t frames = 0, bytes = 0;
  Status write_status;
  const double write_ms = TimeMs([&] {
    auto w = storage::LogWriter::Open(path, wc);
    if (!w.ok()) {
      write_status = w.status();
      return;
    }
    Status s = (*w)->WriteHeader(BenchHeader());
    while (s.ok() && (*w)->bytes_written() < target) {
      auto& f = templates[frames % kTemplates];
      Stamp(&f, frames);
      s = (*w)->WriteFrame(f);
      ++frames;
    }
    if (s.ok()) s = (*w)->Close();
    write_status = s;
    bytes = (*w)->bytes_written();
  });
  if (!write_status.ok()) {
    std::fprintf(stderr, "hdmap-bench logio: write failed: %s\n", write_status.ToString().c_str());
    return 1;
  }
  const double rss_after_write = PeakRssMb();
  if (std::filesystem::file_size(path) != bytes) {
    std::fprintf(stderr, "hdmap-bench logio: file size %ju != bytes written %ju\n",
                 static_cast<uintmax_t>(std::filesystem::file_size(path)), static_cast<uintmax_t>(bytes));
    return 1;
  }
  if (o.cold) {  // the file is fsynced, so its pages are clean and DONTNEED drops them
    const int fd = open(path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd >= 0) {
      fdatasync(fd);
      posix_fadvise(fd, 0, 0, POSIX_FADV_DONTNEED);
      close(fd);
    }
  }

  // --- read ---
  uint64_t read_frames = 0, points_read = 0;
  std::string error;
  const double read_ms = TimeMs([&] {
    auto r = storage::LogReader::Open(path);
    if (!r.ok()) {
      error = r.status().ToString();
      return;
    }
    auto h = (*r)->ReadHeader();
    if (!h.ok()) {
      error = h.status().ToString();
      return;
    }
    hdmap::v1::DriveLogFrame f;
    storage::LidarScan scan;
    const storage::FrameLimits limits;
    for (;;) {
      auto more = (*r)->Next(&f);
      if (!more.ok()) {
        error = more.status().ToString();
        return;
      }
      if (!*more) break;
      if (f.index() != read_frames || f.points().xyzi().size() != static_cast<size_t>(o.points) * 16) {
        error = "frame " + std::to_string(read_frames) + " read back wrong";
        return;
      }
      if (o.unpack) {
        const Status s = storage::UnpackLidarScan(f.points(), &scan);
        if (!s.ok()) {
          error = s.ToString();
          return;
        }
        points_read += scan.size();
      }
      if (o.validate) {
        const Status s = storage::ValidateFrame(f, limits);
        if (!s.ok()) {
          error = s.ToString();
          return;
        }
      }
      ++read_frames;
    }
  });
  if (!error.empty() || read_frames != frames) {
    std::fprintf(stderr, "hdmap-bench logio: read failed: %s (frames %ju of %ju)\n", error.c_str(),
                 static_cast<uintmax_t>(read_frames), static_cast<uintmax_t>(frames));
    return 1;
  }
  const double mb = static_cast<double>(bytes) / 1e6;
  const double write_mb_s = mb / (write_ms / 1000.0);
  const double read_mb_s = mb / (read_ms / 1000.0);
  const double peak = PeakRssMb();
  nlohmann::json out = {{"write_mb_s", write_mb_s},
                        {"read_mb_s", read_mb_s},
                        {"peak_rss_mb", peak},
                        {"bytes", bytes},
                        {"frames", frames},
                        {"points_per_frame", o.points},
                        {"frame_bytes", templates[0].ByteSizeLong()},
                        {"write_s", write_ms / 1000.0},
                        {"read_s", read_ms / 1000.0},
                        {"peak_rss_after_write_mb", rss_after_write},
                        {"rss_at_start_mb", rss_at_start},
                        {"cold", o.cold},
                        {"unpack", o.unpack},
                        {"validate", o.validate},
                        {"sync", !o.no_sync},
                        {"goal_read_mb_s", 500},
                        {"goal_peak_rss_mb", 200}};
  if (o.json) {
    std::cout << out.dump() << std::endl;
  } else {
    std::printf("log: %.1f MB (%ju frames x %d points, %.2f MB/frame) in %s\n", mb, static_cast<uintmax_t>(frames),
                o.points, static_cast<double>(templates[0].ByteSizeLong()) / 1e6, dir.path.c_str());
    std::printf("write: %8.1f MB/s  (%.2f s, fsync %s)\n", write_mb_s, write_ms / 1000.0, o.no_sync ? "off" : "on");
    std::printf("read:  %8.1f MB/s  (%.2f s, %s%s%s)   goal >= 500 MB/s: %s\n", read_mb_s, read_ms / 1000.0,
                o.cold ? "cold cache" : "page cache", o.unpack ? ", unpack" : "", o.validate ? ", validate" : "",
                read_mb_s >= 500 ? "met" : "NOT met");
    std::printf("peak RSS: %.1f MB (at start %.1f MB, after write %.1f MB)   goal < 200 MB: %s\n", peak, rss_at_start,
                rss_after_write, peak < 200 ? "met" : "NOT met");
  }
  return 0;
}

}  // namespace

void AddLogioBench(CLI::App& app) {
  auto o = std::make_shared<LogioOptions>();
  auto* cmd = app.add_subcommand("logio", "drive-log write/read throughput and peak RSS (storage/log)");
  cmd->add_option("--size-mb", o->size_mb, "MiB of log to write and read back")->capture_default_str();
  cmd->add_option("--points", o->points, "LiDAR points per frame")->capture_default_str();
  cmd->add_option("--dir", o->dir, "directory for the temporary log (default: the system temp dir)");
  cmd->add_flag("--json", o->json, "print one JSON object");
  cmd->add_flag("--cold", o->cold, "evict the log from the page cache before reading");
  cmd->add_flag("--unpack", o->unpack, "also unpack every frame's points while reading");
  cmd->add_flag("--validate", o->validate, "also run ValidateFrame on every frame while reading");
  cmd->add_flag("--no-sync", o->no_sync, "skip fsync in Close");
  cmd->callback([o] { g_exit_code = RunLogio(*o); });
}

}  // namespace hdmap::bench
