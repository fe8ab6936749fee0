// JobQueue of the embedded store: leases, heartbeats, attempts, cancellation, concurrency.
#include <gtest/gtest.h>

#include <map>
#include <mutex>
#include <set>
#include <thread>

#include "store_test_util.hpp"

namespace hdmap::storage {
namespace {

using testing::TestMap;

class JobQueueTest : public testing::BackendTest {
 protected:
  void SetUp() override { Open(); }
  void Open(uint32_t max_attempts = 5) {
    EmbeddedStoreConfig c = StoreConfig(dir_.path(), nullptr, clock_.Fn());
    c.max_job_attempts = max_attempts;
    auto s = OpenEmbeddedStore(c);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    stores_ = *s;
    auto m = stores_.tiles->CreateMap(TestMap("m1"));
    ASSERT_TRUE(m.ok() || m.code() == StatusCode::kAlreadyExists) << m.ToString();
  }
  Job Enqueue(const std::string& log) {
    auto j = stores_.jobs->Enqueue("m1", log, "veh-1");
    EXPECT_TRUE(j.ok()) << j.status().ToString();
    clock_.AdvanceMs(1);  // distinct creation times: FIFO order is observable
    return j.ok() ? *j : Job{};
  }
  std::optional<Job> Lease(const std::string& worker, int64_t ms = 10'000) {
    auto l = stores_.jobs->Lease(worker, ms);
    EXPECT_TRUE(l.ok()) << l.status().ToString();
    return l.ok() ? *l : std::nullopt;
  }

  ::hdmap::testing::TempDir dir_;
  testing::FakeClock clock_;
  Stores stores_;
};

TEST_P(JobQueueTest, EnqueueIsIdempotentPerLog) {
  Job a = Enqueue("log-1");
  EXPECT_EQ(a.state, JobState::kQueued);
  EXPECT_EQ(a.map_id, "m1");
  EXPECT_EQ(a.log_id, "log-1");
  EXPECT_EQ(a.vehicle_id, "veh-1");
  EXPECT_EQ(a.attempts, 0u);
  EXPECT_EQ(a.job_id.rfind("job-", 0), 0u);
  Job again = Enqueue("log-1");
  EXPECT_EQ(again.job_id, a.job_id);
  Job b = Enqueue("log-2");
  EXPECT_NE(b.job_id, a.job_id);
  HDMAP_EXPECT_CODE(stores_.jobs->Enqueue("nope", "log-1", "veh-1").status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.jobs->Enqueue("m1", "", "veh-1").status(), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.jobs->Enqueue("m1", "log-3", "veh 1").status(), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.jobs->Get("job-none").status(), kNotFound);
}

TEST_P(JobQueueTest, JobKindsAreTypedAndIdempotentPerTarget) {
  Job drive = Enqueue("log-1");
  EXPECT_EQ(drive.kind, JobKind::kDriveLog);
  EXPECT_EQ(drive.target_id, "");
  auto apply = stores_.jobs->Enqueue(JobSpec::ReviewApply("m1", "reg-1"));
  ASSERT_TRUE(apply.ok()) << apply.status().ToString();
  EXPECT_EQ(apply->kind, JobKind::kReviewApply);
  EXPECT_EQ(apply->target_id, "reg-1");
  EXPECT_EQ(apply->log_id, "");
  EXPECT_EQ(stores_.jobs->Enqueue(JobSpec::ReviewApply("m1", "reg-1"))->job_id, apply->job_id);
  // The same target under another kind is another job; so is another target.
  auto revert = stores_.jobs->Enqueue(JobSpec::Revert("m1", "reg-1"));
  ASSERT_TRUE(revert.ok()) << revert.status().ToString();
  EXPECT_NE(revert->job_id, apply->job_id);
  EXPECT_NE(stores_.jobs->Enqueue(JobSpec::ReviewApply("m1", "reg-2"))->job_id, apply->job_id);
  // A drive log whose id looks like an old review job is just a drive log.
  Job odd = Enqueue("review:reg-1");
  EXPECT_EQ(odd.kind, JobKind::kDriveLog);
  EXPECT_NE(odd.job_id, apply->job_id);
  // Fields a kind does not take are refused.
  JobSpec bad = JobSpec::Revert("m1", "job-x");
  bad.log_id = "log-1";
  HDMAP_EXPECT_CODE(stores_.jobs->Enqueue(bad).status(), kInvalidArgument);
  bad = JobSpec::DriveLog("m1", "log-9", "veh-1");
  bad.target_id = "reg-1";
  HDMAP_EXPECT_CODE(stores_.jobs->Enqueue(bad).status(), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.jobs->Enqueue(JobSpec::ReviewApply("m1", "")).status(), kInvalidArgument);
  JobFilter f;
  f.kind = JobKind::kReviewApply;
  auto listed = stores_.jobs->List(f);
  ASSERT_TRUE(listed.ok()) << listed.status().ToString();
  ASSERT_EQ(listed->size(), 2u);
  for (const Job& j : *listed) EXPECT_EQ(j.kind, JobKind::kReviewApply);
}

TEST_P(JobQueueTest, LeasesGoOldestFirstAndExpire) {
  const Job a = Enqueue("log-a");
  const Job b = Enqueue("log-b");
  auto l1 = Lease("w1", 1000);
  ASSERT_TRUE(l1);
  EXPECT_EQ(l1->job_id, a.job_id);
  EXPECT_EQ(l1->state, JobState::kRunning);
  EXPECT_EQ(l1->lease_owner, "w1");
  EXPECT_EQ(l1->attempts, 1u);
  EXPECT_EQ(l1->lease_expiry_ns, clock_.now->load() + 1000 * 1'000'000LL);
  auto l2 = Lease("w2", 1000);
  ASSERT_TRUE(l2);
  EXPECT_EQ(l2->job_id, b.job_id);
  EXPECT_FALSE(Lease("w3"));  // nothing left

  // w1 keeps heart-beating; w2 dies. After the lease time only w2's job is leased again.
  clock_.AdvanceMs(600);
  JobProgress p{"register", 10, 100, 42.5};
  HDMAP_ASSERT_OK(stores_.jobs->Heartbeat(a.job_id, "w1", 1000, p));
  clock_.AdvanceMs(600);
  auto l3 = Lease("w3", 1000);
  ASSERT_TRUE(l3);
  EXPECT_EQ(l3->job_id, b.job_id);
  EXPECT_EQ(l3->attempts, 2u);
  EXPECT_EQ(l3->lease_owner, "w3");
  EXPECT_FALSE(Lease("w4"));

  // The worker that lost its lease is told so, and cannot finish the job.
  HDMAP_EXPECT_CODE(stores_.jobs->Heartbeat(b.job_id, "w2", 1000, p), kAborted);
  HDMAP_EXPECT_CODE(stores_.jobs->Finish(b.job_id, "w2", JobState::kSucceeded, "r", ""), kAborted);

  auto got = stores_.jobs->Get(a.job_id);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->progress.stage, "register");
  EXPECT_EQ(got->progress.frames_done, 10u);
  EXPECT_EQ(got->progress.frames_total, 100u);
  EXPECT_DOUBLE_EQ(got->progress.eta_s, 42.5);

  HDMAP_ASSERT_OK(stores_.jobs->Finish(a.job_id, "w1", JobState::kSucceeded, std::string("\x01\x00proto", 7), ""));
  got = stores_.jobs->Get(a.job_id);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->state, JobState::kSucceeded);
  EXPECT_EQ(got->result, std::string("\x01\x00proto", 7));
  HDMAP_EXPECT_CODE(stores_.jobs->Finish(a.job_id, "w1", JobState::kSucceeded, "", ""), kAborted);
  HDMAP_EXPECT_CODE(stores_.jobs->Heartbeat(a.job_id, "w1", 1000, p), kAborted);

  // A lease that ran out is lost even if nobody took the job yet.
  clock_.AdvanceMs(1001);
  HDMAP_EXPECT_CODE(stores_.jobs->Heartbeat(b.job_id, "w3", 1000, p), kAborted);
  HDMAP_EXPECT_CODE(stores_.jobs->Finish(b.job_id, "w3", JobState::kQueued, "", ""), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.jobs->Lease("w1", 0).status(), kInvalidArgument);
  p.eta_s = std::nan("");
  HDMAP_EXPECT_CODE(stores_.jobs->Heartbeat(b.job_id, "w3", 1000, p), kInvalidArgument);
}

TEST_P(JobQueueTest, AJobWhoseWorkersKeepDyingFailsAfterMaxAttempts) {
  Open(/*max_attempts=*/3);
  const Job j = Enqueue("log-a");
  for (uint32_t attempt = 1; attempt <= 3; ++attempt) {
    auto l = Lease(testing::Num("w", attempt), 100);
    ASSERT_TRUE(l);
    EXPECT_EQ(l->attempts, attempt);
    clock_.AdvanceMs(101);  // the worker dies
  }
  EXPECT_FALSE(Lease("w4"));
  auto got = stores_.jobs->Get(j.job_id);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->state, JobState::kFailed);
  EXPECT_NE(got->error.find("lease expired 3 times"), std::string::npos) << got->error;
}

TEST_P(JobQueueTest, Cancellation) {
  const Job queued = Enqueue("log-a");
  const Job running = Enqueue("log-b");
  HDMAP_ASSERT_OK(stores_.jobs->Cancel(queued.job_id));
  EXPECT_EQ(stores_.jobs->Get(queued.job_id)->state, JobState::kCancelled);
  auto l = Lease("w1", 1000);
  ASSERT_TRUE(l);
  EXPECT_EQ(l->job_id, running.job_id);  // the cancelled job is never leased

  HDMAP_ASSERT_OK(stores_.jobs->Cancel(running.job_id));
  EXPECT_TRUE(stores_.jobs->Get(running.job_id)->cancel_requested);
  EXPECT_EQ(stores_.jobs->Get(running.job_id)->state, JobState::kRunning);
  HDMAP_EXPECT_CODE(stores_.jobs->Heartbeat(running.job_id, "w1", 1000, {}), kCancelled);
  HDMAP_ASSERT_OK(stores_.jobs->Finish(running.job_id, "w1", JobState::kCancelled, "", "cancelled by user"));
  EXPECT_EQ(stores_.jobs->Get(running.job_id)->state, JobState::kCancelled);
  HDMAP_EXPECT_CODE(stores_.jobs->Cancel(running.job_id), kFailedPrecondition);
  HDMAP_EXPECT_CODE(stores_.jobs->Cancel("job-none"), kNotFound);

  // A cancel request on a job whose worker died ends it instead of re-leasing it.
  const Job orphan = Enqueue("log-c");
  ASSERT_TRUE(Lease("w2", 100));
  HDMAP_ASSERT_OK(stores_.jobs->Cancel(orphan.job_id));
  clock_.AdvanceMs(101);
  EXPECT_FALSE(Lease("w3"));
  EXPECT_EQ(stores_.jobs->Get(orphan.job_id)->state, JobState::kCancelled);
}

TEST_P(JobQueueTest, AReleasedJobIsQueuedAgainAtOnceWithoutCountingTheLease) {
  const Job a = Enqueue("log-1");
  auto l = Lease("w1", 60'000);
  ASSERT_TRUE(l && l->job_id == a.job_id);
  JobProgress p;
  p.stage = "dynamic";
  p.frames_done = 40;
  p.frames_total = 100;
  ASSERT_TRUE(stores_.jobs->Heartbeat(a.job_id, "w1", 60'000, p).ok());
  // Only the lease holder may give it back.
  HDMAP_EXPECT_CODE(stores_.jobs->Release(a.job_id, "w2"), kAborted);
  ASSERT_TRUE(stores_.jobs->Release(a.job_id, "w1").ok());
  Job j = stores_.jobs->Get(a.job_id).value();
  EXPECT_EQ(j.state, JobState::kQueued);
  EXPECT_EQ(j.attempts, 0u);
  EXPECT_EQ(j.progress.stage, "");
  EXPECT_EQ(j.progress.frames_done, 0u);
  // Another worker takes it at once (no lease to wait out); the first lost its lease.
  auto l2 = Lease("w2", 60'000);
  ASSERT_TRUE(l2 && l2->job_id == a.job_id);
  EXPECT_EQ(l2->attempts, 1u);
  HDMAP_EXPECT_CODE(stores_.jobs->Heartbeat(a.job_id, "w1", 60'000, p), kAborted);
  HDMAP_EXPECT_CODE(stores_.jobs->Release(a.job_id, "w1"), kAborted);
  // Released with a cancel request pending: cancelled, not queued again.
  ASSERT_TRUE(stores_.jobs->Cancel(a.job_id).ok());
  ASSERT_TRUE(stores_.jobs->Release(a.job_id, "w2").ok());
  EXPECT_EQ(stores_.jobs->Get(a.job_id)->state, JobState::kCancelled);
  EXPECT_FALSE(Lease("w3"));
  HDMAP_EXPECT_CODE(stores_.jobs->Release("job-none", "w1"), kNotFound);
}

TEST_P(JobQueueTest, ListFiltersNewestFirst) {
  const Job a = Enqueue("log-a");
  const Job b = Enqueue("log-b");
  auto other = stores_.jobs->Enqueue("m1", "log-c", "veh-2");
  ASSERT_TRUE(other.ok());
  ASSERT_TRUE(Lease("w1"));  // leases a
  JobFilter f;
  auto all = stores_.jobs->List(f);
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  ASSERT_EQ(all->size(), 3u);
  EXPECT_EQ((*all)[0].job_id, other->job_id);
  EXPECT_EQ((*all)[2].job_id, a.job_id);
  f.vehicle_id = "veh-1";
  EXPECT_EQ(stores_.jobs->List(f)->size(), 2u);
  f.state = JobState::kQueued;
  auto queued = stores_.jobs->List(f);
  ASSERT_EQ(queued->size(), 1u);
  EXPECT_EQ((*queued)[0].job_id, b.job_id);
  JobFilter by_log;
  by_log.log_id = "log-c";
  ASSERT_EQ(stores_.jobs->List(by_log)->size(), 1u);
  JobFilter limited;
  limited.limit = 1;
  EXPECT_EQ(stores_.jobs->List(limited)->size(), 1u);
  // Keyset paging after (created_ns, job_id) of the newest-first order; a cursor job no longer
  // stored still bounds by its time.
  limited.after = std::make_pair((*all)[0].created_ns, (*all)[0].job_id);
  auto next = stores_.jobs->List(limited);
  ASSERT_TRUE(next.ok()) << next.status().ToString();
  ASSERT_EQ(next->size(), 1u);
  EXPECT_EQ((*next)[0].job_id, (*all)[1].job_id);
  limited.limit = 0;
  limited.after = std::make_pair((*all)[1].created_ns, std::string("job-gone"));
  next = stores_.jobs->List(limited);
  ASSERT_TRUE(next.ok());
  ASSERT_EQ(next->size(), 1u);
  EXPECT_EQ((*next)[0].job_id, a.job_id);
  JobFilter bad;
  bad.map_id = "bad/map";
  HDMAP_EXPECT_CODE(stores_.jobs->List(bad).status(), kInvalidArgument);
}

// Several workers lease at once, in one process (threads on one store) and as separate store
// instances over the same files (separate SQLite connections, as separate processes would have):
// every job is leased exactly once.
TEST_P(JobQueueTest, ConcurrentWorkersLeaseEachJobOnce) {
  constexpr int kJobs = 120;
  std::set<std::string> all;
  for (int i = 0; i < kJobs; ++i) all.insert(stores_.jobs->Enqueue("m1", testing::Num("log-", i), "veh-1")->job_id);
  ASSERT_EQ(all.size(), static_cast<size_t>(kJobs));
  auto second = OpenEmbeddedStore(StoreConfig(dir_.path(), nullptr, clock_.Fn()));
  ASSERT_TRUE(second.ok()) << second.status().ToString();

  std::mutex mu;
  std::map<std::string, int> leased;  // job -> times leased
  int errors = 0;
  auto worker = [&](std::shared_ptr<JobQueue> q, std::string name) {
    while (true) {
      auto l = q->Lease(name, 60'000);
      std::lock_guard<std::mutex> lock(mu);
      if (!l.ok()) {
        ++errors;
        ADD_FAILURE() << l.status().ToString();
        return;
      }
      if (!l->has_value()) return;
      ++leased[(*l)->job_id];
    }
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < 3; ++t) threads.emplace_back(worker, stores_.jobs, testing::Num("a", t));
  for (int t = 0; t < 3; ++t) threads.emplace_back(worker, second->jobs, testing::Num("b", t));
  for (auto& t : threads) t.join();
  EXPECT_EQ(errors, 0);
  EXPECT_EQ(leased.size(), static_cast<size_t>(kJobs));
  for (const auto& [job, n] : leased) EXPECT_EQ(n, 1) << job;
  for (const auto& [job, n] : leased) EXPECT_TRUE(all.count(job)) << job;
}

// Two replicas enqueueing the job of one log at once (a retried CommitUpload): one job.
TEST_P(JobQueueTest, ConcurrentEnqueuesOfOneLogFromTwoInstancesMakeOneJob) {
  auto second = OpenEmbeddedStore(StoreConfig(dir_.path(), nullptr, clock_.Fn()));
  ASSERT_TRUE(second.ok()) << second.status().ToString();
  for (int round = 0; round < 5; ++round) {
    std::vector<Result<Job>> got(6, Status::Internal("not run"));
    std::vector<std::thread> threads;
    for (size_t i = 0; i < got.size(); ++i) {
      threads.emplace_back([&, i] {
        got[i] = (i % 2 == 0 ? *stores_.jobs : *second->jobs).Enqueue("m1", testing::Num("same-", round), "veh-1");
      });
    }
    for (auto& t : threads) t.join();
    for (const auto& g : got) {
      ASSERT_TRUE(g.ok()) << "round " << round << ": " << g.status().ToString();
      EXPECT_EQ(g->job_id, got[0]->job_id);
    }
  }
  JobFilter f;
  f.vehicle_id = "veh-1";
  auto all = second->jobs->List(f);
  ASSERT_TRUE(all.ok());
  EXPECT_EQ(all->size(), 5u);
}

INSTANTIATE_TEST_SUITE_P(Backends, JobQueueTest, testing::kBackends, testing::BackendName);

}  // namespace
}  // namespace hdmap::storage
