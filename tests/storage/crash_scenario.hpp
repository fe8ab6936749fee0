// The workload of the crash test, shared by the test and its child process (store_crash_child):
// per step i, an upload of log i in chunks, then the commit of job i (tiles + report), then the
// commit of the upload. The child reports every acknowledgement through a pipe.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "store_fixtures.hpp"

namespace hdmap::storage::testing {

inline constexpr int kCrashSteps = 3;
inline constexpr size_t kCrashChunk = 32 * 1024;
inline const char* const kCrashMap = "m1";

struct CrashScenario {
  std::vector<JobCommit> jobs;
  std::vector<std::string> logs;
  std::vector<UploadRequest> uploads;
};

/// Deterministic: the parent and the child build byte-identical blobs and logs.
inline CrashScenario MakeCrashScenario() {
  CrashScenario s;
  for (int i = 0; i < kCrashSteps; ++i) {
    JobCommit c;
    c.map_id = kCrashMap;
    c.job_id = "job-" + std::to_string(i);
    // Tile (0, 0) changes in every job (its versions must follow the jobs in order); tile (1, i)
    // is new in each.
    c.tiles.push_back(MakeWrite(kCrashMap, {0, 0}, 10 * i + 1));
    c.tiles.push_back(MakeWrite(kCrashMap, {1, i}, 10 * i + 2));
    ChangeReport r;
    ChangeRegion region;
    region.region_id = "r-" + std::to_string(i % 2);
    region.supporting_logs = static_cast<uint32_t>(i + 1);
    region.job_ids = {c.job_id};
    r.regions.push_back(region);
    r.summary_json = "{\"step\": " + std::to_string(i) + "}";
    c.report = r;
    s.jobs.push_back(std::move(c));

    s.logs.push_back(LogBytes(100'000 + 1'000 * static_cast<size_t>(i), 100u + static_cast<unsigned>(i)));
    UploadRequest u;
    u.log_id = "log-" + std::to_string(i);
    u.vehicle_id = "veh-1";
    u.map_id = kCrashMap;
    u.size_bytes = s.logs.back().size();
    u.sha256_hex = Sha256Of(s.logs.back());
    s.uploads.push_back(u);
  }
  return s;
}

/// One acknowledgement, written with a single write(2) (atomic on a pipe).
struct CrashAck {
  char kind = 0;  ///< 'B' upload begun, 'C' chunk acknowledged, 'J' job committed, 'U' upload committed
  int32_t step = 0;
  uint64_t value = 0;  ///< 'C': durable offset; 'J': map version
  char upload_id[48] = {};
};

inline void SendAck(int fd, char kind, int step, uint64_t value, const std::string& upload_id) {
  CrashAck a;
  a.kind = kind;
  a.step = step;
  a.value = value;
  std::strncpy(a.upload_id, upload_id.c_str(), sizeof(a.upload_id) - 1);
  const ssize_t n = ::write(fd, &a, sizeof(a));
  (void)n;
}

}  // namespace hdmap::storage::testing
