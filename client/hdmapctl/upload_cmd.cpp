// hdmapctl upload LOG: uploads a drive log to hdmapd with a progress line (MB/s, ETA) on stderr
// and automatic resume after a dropped connection; prints the upload and job ids.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <iostream>

#include "service_common.hpp"

namespace hdmap::cli {
namespace {

struct UploadFlags {
  std::string log;
  double chunk_mb = 4.0;
  double window_mb = 32.0;
  int attempts = 20;
  bool quiet = false;
};

int RunUpload(const UploadFlags& f, const GlobalOptions& g) {
  if (f.chunk_mb <= 0 || f.window_mb < f.chunk_mb) return UsageError("--chunk-mb must be > 0 and <= --window-mb");
  if (f.attempts < 1) return UsageError("--attempts must be >= 1");
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  client::UploadOptions o;
  o.chunk_bytes = static_cast<uint64_t>(f.chunk_mb * (1 << 20));
  o.window_bytes = static_cast<uint64_t>(f.window_mb * (1 << 20));
  o.max_attempts = f.attempts;
  const bool tty = ::isatty(2);
  auto last = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  if (!f.quiet) {
    o.on_progress = [&](const client::UploadProgress& p) {
      const auto now = std::chrono::steady_clock::now();
      const bool final = p.acked_bytes == p.total_bytes;
      if (!final && now - last < std::chrono::milliseconds(tty ? 200 : 1000)) return;
      last = now;
      const double frac = p.total_bytes ? double(p.acked_bytes) / p.total_bytes : 1.0;
      const int width = 30, fill = static_cast<int>(frac * width);
      std::fprintf(stderr, "%s[%s%s] %5.1f%% %.1f/%.1f MB %.1f MB/s ETA %.1f s%s%s", tty ? "\r" : "",
                   std::string(fill, '#').c_str(), std::string(width - fill, '.').c_str(), 100 * frac,
                   p.acked_bytes / 1e6, p.total_bytes / 1e6, p.mb_per_s, p.eta_s,
                   p.reconnects ? (" (resumed " + std::to_string(p.reconnects) + "x)").c_str() : "",
                   tty && !final ? "" : "\n");
      std::fflush(stderr);
    };
  }
  auto r = (*client)->UploadLog(f.log, o);
  if (!r.ok()) return Fail(r.status());
  if (g.json) {
    PrintJson({{"upload_id", r->upload_id},
               {"job_id", r->job_id},
               {"log_id", r->log_id},
               {"duplicate", r->duplicate},
               {"bytes", r->bytes},
               {"bytes_sent", r->bytes_sent},
               {"reconnects", r->reconnects},
               {"seconds", r->seconds},
               {"mb_per_s", r->mb_per_s}});
  } else {
    if (r->duplicate) {
      std::cout << "log " << r->log_id << " was uploaded before: job " << r->job_id << " (not processed again)\n";
    } else {
      std::cout << "uploaded " << r->log_id << " (" << r->bytes << " bytes, " << r->mb_per_s << " MB/s"
                << (r->reconnects ? ", resumed " + std::to_string(r->reconnects) + "x" : "") << ")\n";
      std::cout << "upload " << r->upload_id << "\njob " << r->job_id << "\n";
    }
  }
  return kExitOk;
}

}  // namespace

void AddUploadCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto f = std::make_shared<UploadFlags>();
  auto* up = app.add_subcommand("upload", "upload a drive log (resumes automatically after a dropped connection)");
  up->add_option("log", f->log, "drive-log file (.hdlog)")->required();
  up->add_option("--chunk-mb", f->chunk_mb, "MiB per chunk (default 4)");
  up->add_option("--window-mb", f->window_mb, "MiB in flight before acknowledgement (default 32)");
  up->add_option("--attempts", f->attempts, "connection attempts in total (default 20)");
  up->add_flag("--quiet", f->quiet, "no progress line");
  up->callback([f, &g, exit_code] { *exit_code = RunUpload(*f, g); });
}

}  // namespace hdmap::cli
