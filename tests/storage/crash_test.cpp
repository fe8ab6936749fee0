// Crash atomicity: a child process (store_crash_child) runs uploads and job commits and is killed
// with SIGKILL at every kind of point (at its n-th file-layer call, before or after it, swept over
// the whole run; and from outside at random moments, which also lands inside SQLite commits).
// After each kill the store is reopened: no commit is half visible, every tile version's blobs
// decode and are the bytes committed, acknowledged upload bytes are intact, and every
// interrupted upload resumes and commits. SIGKILL leaves the page cache intact, so this proves
// atomicity and recovery, not fsync: durability_test checks the fsync order.
#include <fcntl.h>
#include <poll.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <thread>

#include "crash_scenario.hpp"
#include "store_test_util.hpp"

#ifndef HDMAP_STORE_CRASH_CHILD
#error "HDMAP_STORE_CRASH_CHILD must name the store_crash_child executable"
#endif

namespace hdmap::storage {
namespace {

using testing::CrashAck;
using testing::CrashScenario;
using testing::kCrashMap;
using testing::kCrashSteps;
namespace fs = std::filesystem;

std::string ReadAll(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

struct ChildRun {
  bool killed = false;  // died of SIGKILL
  int exit_code = -1;   // when it exited
  std::vector<CrashAck> acks;
  double seconds = 0.0;
};

// Runs the child; `external_kill_ms` >= 0 kills it from here after that many ms.
ChildRun RunChild(const std::string& root, long long kill_at, bool kill_after, bool fsync, int external_kill_ms) {
  ChildRun out;
  int p[2];
  if (::pipe(p) != 0) {
    ADD_FAILURE() << "pipe failed";
    return out;
  }
  const std::string a_kill = std::to_string(kill_at), a_after = kill_after ? "1" : "0", a_fsync = fsync ? "1" : "0",
                    a_fd = std::to_string(p[1]);
  const auto start = std::chrono::steady_clock::now();
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(p[0]);
    ::execl(HDMAP_STORE_CRASH_CHILD, "store_crash_child", root.c_str(), a_kill.c_str(), a_after.c_str(),
            a_fsync.c_str(), a_fd.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::close(p[1]);
  if (pid < 0) {
    ::close(p[0]);
    ADD_FAILURE() << "fork failed";
    return out;
  }
  if (external_kill_ms >= 0) {
    std::this_thread::sleep_for(std::chrono::milliseconds(external_kill_ms));
    ::kill(pid, SIGKILL);
  }
  // Read acknowledgements until the child is gone (EOF), with a deadline against a hang.
  std::string buf;
  const auto deadline = start + std::chrono::seconds(60);
  while (true) {
    pollfd pf{p[0], POLLIN, 0};
    const int left_ms = static_cast<int>(
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now()).count());
    if (left_ms <= 0 || ::poll(&pf, 1, left_ms) <= 0) {
      ::kill(pid, SIGKILL);
      ADD_FAILURE() << "the child did not finish within 60 s";
      break;
    }
    char chunk[4096];
    const ssize_t n = ::read(p[0], chunk, sizeof(chunk));
    if (n <= 0) break;
    buf.append(chunk, static_cast<size_t>(n));
  }
  ::close(p[0]);
  int status = 0;
  ::waitpid(pid, &status, 0);
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  out.killed = WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL;
  out.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  for (size_t off = 0; off + sizeof(CrashAck) <= buf.size(); off += sizeof(CrashAck)) {
    CrashAck a;
    std::memcpy(&a, buf.data() + off, sizeof(a));
    out.acks.push_back(a);
  }
  return out;
}

class CrashTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scenario_ = new CrashScenario(testing::MakeCrashScenario());
    base_ = new TileWrite(testing::MakeWrite(kCrashMap, {0, 0}, 999));
  }
  static void TearDownTestSuite() {
    delete scenario_;
    delete base_;
  }

  // fsync off in this process: what is checked here is recovery from the child's crash (the page
  // cache survives SIGKILL), and the fsyncs only cost time.
  static EmbeddedStoreConfig Config(const std::string& root) {
    EmbeddedStoreConfig c = testing::ConfigFor(root);
    c.fsync = false;
    return c;
  }

  // A store with the map and one base commit, closed again before the child opens it.
  void Prepare(const std::string& root) {
    auto s = OpenEmbeddedStore(Config(root));
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    HDMAP_ASSERT_OK(s->tiles->CreateMap(testing::TestMap(kCrashMap)));
    ASSERT_TRUE(s->tiles->CommitJob({kCrashMap, "job-base", {*base_}, std::nullopt, std::nullopt}).ok());
  }

  // Everything that must hold after a crash, then completes the workload on the reopened store.
  void Verify(const std::string& root, const ChildRun& run, const std::string& label) {
    SCOPED_TRACE(label);
    const CrashScenario& sc = *scenario_;
    int acked_jobs = 0;
    std::map<int, uint64_t> acked_offset;
    std::map<int, std::string> upload_id;
    std::map<int, bool> upload_committed;
    for (const CrashAck& a : run.acks) {
      if (a.kind == 'J') acked_jobs = std::max(acked_jobs, a.step + 1);
      if (a.kind == 'C') acked_offset[a.step] = std::max(acked_offset[a.step], a.value);
      if (a.kind == 'B' || a.kind == 'C') upload_id[a.step] = a.upload_id;
      if (a.kind == 'U') upload_committed[a.step] = true;
    }

    // Acknowledged upload bytes are on disk before the store even looks at them.
    for (const auto& [step, offset] : acked_offset) {
      const std::string part = (fs::path(root) / "uploads" / (upload_id[step] + ".part")).string();
      const std::string log = (fs::path(root) / "logs" / (sc.uploads[step].log_id + ".hdlog")).string();
      const std::string stored = fs::exists(part) ? ReadAll(part) : ReadAll(log);
      ASSERT_GE(stored.size(), offset) << "step " << step;
      EXPECT_EQ(stored.substr(0, offset), sc.logs[step].substr(0, offset)) << "step " << step;
    }

    auto opened = OpenEmbeddedStore(Config(root));
    ASSERT_TRUE(opened.ok()) << opened.status().ToString();
    Stores s = *opened;

    // Jobs: applied ones form a prefix that covers every acknowledged commit, plus at most the one
    // in flight; the map version counts exactly the applied commits.
    int applied = 0;
    for (int i = 0; i < kCrashSteps; ++i) {
      auto a = s.tiles->IsJobApplied(kCrashMap, sc.jobs[i].job_id);
      ASSERT_TRUE(a.ok()) << a.status().ToString();
      if (*a) {
        EXPECT_EQ(applied, i) << "applied jobs must be a prefix";
        applied = i + 1;
      }
    }
    EXPECT_GE(applied, acked_jobs);
    EXPECT_LE(applied, acked_jobs + 1);
    EXPECT_EQ(s.tiles->GetMap(kCrashMap)->map_version, 1u + static_cast<uint64_t>(applied));

    // Tiles: each key's versions are exactly the applied jobs that wrote it, in order, and every
    // version's blobs are the bytes that job committed.
    std::map<std::pair<int, int>, std::vector<std::pair<std::string, const TileWrite*>>> expected;
    expected[{0, 0}].push_back({"job-base", base_});
    for (int i = 0; i < applied; ++i) {
      for (const TileWrite& w : sc.jobs[i].tiles) expected[{w.key.ix, w.key.iy}].push_back({sc.jobs[i].job_id, &w});
    }
    for (int i = applied; i < kCrashSteps; ++i) {
      for (const TileWrite& w : sc.jobs[i].tiles) {
        if (!expected.count({w.key.ix, w.key.iy})) expected[{w.key.ix, w.key.iy}] = {};
      }
    }
    for (const auto& [k, versions] : expected) {
      const core::TileKey key{k.first, k.second};
      auto latest = s.tiles->GetTileInfo(kCrashMap, key);
      if (versions.empty()) {
        EXPECT_EQ(latest.status().code(), StatusCode::kNotFound) << "tile of an unapplied job is visible";
        continue;
      }
      ASSERT_TRUE(latest.ok()) << latest.status().ToString();
      ASSERT_EQ(latest->version, versions.size());
      for (uint64_t v = 1; v <= versions.size(); ++v) {
        auto info = s.tiles->GetTileInfo(kCrashMap, key, v);
        ASSERT_TRUE(info.ok());
        EXPECT_EQ(info->job_id, versions[v - 1].first);
        for (int profile : {1, 2}) {
          auto blob = s.tiles->ReadTileBlob(kCrashMap, key, v, profile);
          ASSERT_TRUE(blob.ok()) << blob.status().ToString();
          EXPECT_EQ(*blob, profile == 1 ? versions[v - 1].second->exact_blob : versions[v - 1].second->compact_blob);
          EXPECT_TRUE(codec::DecodeTile(*blob).ok());
        }
      }
    }
    // Reports commit with their job, never without it.
    for (int i = 0; i < kCrashSteps; ++i) {
      auto r = s.reports->GetReport("rep:" + std::string(kCrashMap) + ":" + sc.jobs[i].job_id);
      EXPECT_EQ(r.ok(), i < applied) << "report of job " << i << ": " << r.status().ToString();
    }

    // Uploads: committed ones are intact; open ones keep their acknowledged bytes and resume.
    for (int i = 0; i < kCrashSteps; ++i) {
      const std::string& log = sc.logs[i];
      std::string id = upload_id.count(i) ? upload_id[i] : std::string();
      if (upload_committed[i]) {
        EXPECT_EQ(s.logs->GetUpload(id)->state, UploadState::kCommitted);
      } else {
        auto up = s.logs->BeginUpload(sc.uploads[i]);
        if (up.ok()) {
          if (!id.empty()) {
            EXPECT_EQ(up->upload_id, id) << "the interrupted upload resumes";
          }
          EXPECT_GE(up->durable_offset, acked_offset[i]);
          for (uint64_t off = up->durable_offset; off < log.size(); off += testing::kCrashChunk) {
            auto r = s.logs->AppendChunk(up->upload_id, off, std::string_view(log).substr(off, testing::kCrashChunk));
            ASSERT_TRUE(r.ok()) << r.status().ToString();
          }
          auto c = s.logs->CommitUpload(up->upload_id);
          ASSERT_TRUE(c.ok()) << c.status().ToString();
        } else {
          // Committed just before the kill, unacknowledged: the store recognises the log.
          ASSERT_EQ(up.status().code(), StatusCode::kAlreadyExists) << up.status().ToString();
        }
      }
      auto path = s.logs->LogPath(sc.uploads[i].log_id);
      ASSERT_TRUE(path.ok()) << path.status().ToString();
      EXPECT_EQ(ReadAll(*path), log) << "log " << i;
    }
    // The store goes on: the remaining jobs commit with contiguous versions.
    for (int i = applied; i < kCrashSteps; ++i) {
      auto v = s.tiles->CommitJob(sc.jobs[i]);
      ASSERT_TRUE(v.ok()) << v.status().ToString();
      EXPECT_EQ(*v, 2u + static_cast<uint64_t>(i));
    }
  }

  static CrashScenario* scenario_;
  static TileWrite* base_;
};

CrashScenario* CrashTest::scenario_ = nullptr;
TileWrite* CrashTest::base_ = nullptr;

TEST_F(CrashTest, KilledAtEveryKindOfFileOperation) {
  long long total_ops = 0;
  {
    ::hdmap::testing::TempDir dir;
    Prepare(dir.path());
    const ChildRun dry = RunChild(dir.path(), 0, false, false, -1);
    ASSERT_EQ(dry.exit_code, 0);
    ASSERT_FALSE(dry.acks.empty());
    ASSERT_EQ(dry.acks.back().kind, 'E');
    total_ops = static_cast<long long>(dry.acks.back().value);
    Verify(dir.path(), dry, "complete run");
  }
  ASSERT_GT(total_ops, 50);
  // 32 kill points spread over the run, alternating before/after the call.
  constexpr int kPoints = 32;
  int killed = 0;
  for (int n = 0; n < kPoints; ++n) {
    const long long at = 1 + (total_ops - 1) * n / (kPoints - 1);
    const bool after = n % 2 == 1;
    ::hdmap::testing::TempDir dir;
    Prepare(dir.path());
    const ChildRun run = RunChild(dir.path(), at, after, false, -1);
    ASSERT_TRUE(run.killed || run.exit_code == 0) << "exit " << run.exit_code;
    killed += run.killed;
    Verify(dir.path(), run,
           "killed " + std::string(after ? "after" : "before") + " file call " + std::to_string(at) + " of " +
               std::to_string(total_ops));
    if (HasFatalFailure()) return;
  }
  EXPECT_GE(killed, kPoints - 2);
  std::printf("[ crash    ] %d kill points over %lld file-layer calls, %d killed\n", kPoints, total_ops, killed);
}

TEST_F(CrashTest, KilledAtRandomMomentsWithFsyncOn) {
  double full_s = 0.0;
  {
    ::hdmap::testing::TempDir dir;
    Prepare(dir.path());
    const ChildRun dry = RunChild(dir.path(), 0, false, true, -1);
    ASSERT_EQ(dry.exit_code, 0);
    full_s = dry.seconds;
    Verify(dir.path(), dry, "complete run with fsync");
  }
  std::mt19937 rng(20240611);
  std::uniform_int_distribution<int> when(0, std::max(1, static_cast<int>(full_s * 1000)));
  for (int n = 0; n < 6; ++n) {
    const int ms = when(rng);
    ::hdmap::testing::TempDir dir;
    Prepare(dir.path());
    const ChildRun run = RunChild(dir.path(), 0, false, true, ms);
    ASSERT_TRUE(run.killed || run.exit_code == 0) << "exit " << run.exit_code;
    Verify(dir.path(), run, "killed after " + std::to_string(ms) + " ms of " + std::to_string(full_s * 1000) + " ms");
    if (HasFatalFailure()) return;
  }
}

}  // namespace
}  // namespace hdmap::storage
