// The process the crash test kills: runs the crash scenario against an embedded store and reports
// each acknowledgement on a pipe. With KILL_AT = n > 0 it raises SIGKILL on itself at its n-th
// file-layer call (before the call, or right after it with KILL_AFTER = 1); the test also kills
// it with SIGKILL from outside at random moments (inside SQLite's commits, too).
//
//   store_crash_child ROOT KILL_AT KILL_AFTER FSYNC ACK_FD
// Exit codes: 0 done (a final 'E' ack carries the number of file-layer calls), 2 usage, 10+ a
// store call failed.
#include <atomic>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <string>
#include <thread>

#include "crash_scenario.hpp"

using namespace hdmap::storage;           // NOLINT(google-build-using-namespace)
using namespace hdmap::storage::testing;  // NOLINT(google-build-using-namespace)

int main(int argc, char** argv) {
  if (argc != 6) {
    std::fprintf(stderr, "usage: %s ROOT KILL_AT KILL_AFTER FSYNC ACK_FD\n", argv[0]);
    return 2;
  }
  const std::string root = argv[1];
  const long long kill_at = std::atoll(argv[2]);
  const bool kill_after = std::atoi(argv[3]) != 0;
  const bool fsync = std::atoi(argv[4]) != 0;
  const int fd = std::atoi(argv[5]);
  const CrashScenario sc = MakeCrashScenario();

  auto fs = std::make_shared<HookedFs>();
  // One commit writes its blobs on several threads: the n-th call is counted across them. Each
  // call's before-hook takes a number; the after-hook of call n kills when KILL_AFTER is set.
  std::atomic<long long> ops{0};
  std::mutex numbers_mu;
  std::map<std::pair<std::thread::id, std::string>, long long> number_of;  // in-flight call -> number
  fs->hook = [&](const FsEvent& e, bool after) {
    const auto key = std::make_pair(std::this_thread::get_id(), e.op + " " + e.path);
    if (!after) {
      const long long n = ++ops;
      if (n == kill_at && !kill_after) std::raise(SIGKILL);
      std::lock_guard<std::mutex> l(numbers_mu);
      number_of[key] = n;
    } else {
      long long n = 0;
      {
        std::lock_guard<std::mutex> l(numbers_mu);
        n = number_of[key];
        number_of.erase(key);
      }
      if (n == kill_at && kill_after) std::raise(SIGKILL);
    }
  };
  EmbeddedStoreConfig config = ConfigFor(root, fs);
  config.fsync = fsync;
  auto opened = OpenEmbeddedStore(config);
  if (!opened.ok()) {
    std::fprintf(stderr, "open: %s\n", opened.status().ToString().c_str());
    return 10;
  }
  Stores stores = *opened;
  for (int i = 0; i < kCrashSteps; ++i) {
    auto up = stores.logs->BeginUpload(sc.uploads[i]);
    if (!up.ok()) {
      std::fprintf(stderr, "begin %d: %s\n", i, up.status().ToString().c_str());
      return 11;
    }
    SendAck(fd, 'B', i, 0, up->upload_id);
    const std::string& log = sc.logs[i];
    for (uint64_t off = 0; off < log.size(); off += kCrashChunk) {
      auto r = stores.logs->AppendChunk(up->upload_id, off, std::string_view(log).substr(off, kCrashChunk));
      if (!r.ok()) {
        std::fprintf(stderr, "append %d@%llu: %s\n", i, static_cast<unsigned long long>(off),
                     r.status().ToString().c_str());
        return 12;
      }
      SendAck(fd, 'C', i, *r, up->upload_id);
    }
    auto v = stores.tiles->CommitJob(sc.jobs[i]);
    if (!v.ok()) {
      std::fprintf(stderr, "commit job %d: %s\n", i, v.status().ToString().c_str());
      return 13;
    }
    SendAck(fd, 'J', i, *v, up->upload_id);
    auto c = stores.logs->CommitUpload(up->upload_id);
    if (!c.ok()) {
      std::fprintf(stderr, "commit upload %d: %s\n", i, c.status().ToString().c_str());
      return 14;
    }
    SendAck(fd, 'U', i, 0, up->upload_id);
  }
  SendAck(fd, 'E', 0, static_cast<uint64_t>(ops.load()), "");
  return 0;
}
