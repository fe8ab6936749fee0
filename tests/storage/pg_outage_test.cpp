// A PostgreSQL outage under a running store: the test's own server (tools/pg-test.sh, not the
// shared fixture's) is stopped while the store holds pooled sessions, mid-upload and with jobs
// queued. While it is down every call fails UNAVAILABLE naming PostgreSQL and nothing is half
// done; once it is back the same store object (no process restart) serves again from its first
// call: the commit that failed succeeds once, the upload resumes at its durable offset and its
// bytes hash right, the queue leases. A restart between two calls costs no failed call at all
// (dead pooled sessions are replaced at the start of the next transaction).
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <thread>
#include <vector>

#include "store_test_util.hpp"
#include "testing/pg_server.hpp"

namespace hdmap::storage {
namespace {

using testing::MakeWrite;
using testing::TestMap;

using PgServer = ::hdmap::testing::PgServer;

JobCommit OneTile(const std::string& job, unsigned seed) {
  JobCommit c;
  c.map_id = "m1";
  c.job_id = job;
  c.tiles = {MakeWrite("m1", {0, 0}, seed)};
  return c;
}

TEST(PostgresOutage, CallsFailUnavailableWhileItIsDownAndTheStoreRecoversOnItsOwn) {
  PgServer pg;
  ASSERT_TRUE(pg.ok());
  ::hdmap::testing::TempDir root;
  EmbeddedStoreConfig c = testing::ConfigFor(root.path());
  c.database_url = pg.url();
  c.database_connections = 3;
  auto s = OpenEmbeddedStore(c);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));
  ASSERT_TRUE(s->tiles->CommitJob(OneTile("job-1", 1)).ok());
  ASSERT_TRUE(s->jobs->Enqueue("m1", "log-a", "veh-1").ok());
  const std::string log = testing::LogBytes(400000, 9);
  auto up = s->logs->BeginUpload({"log-u", "veh-1", "m1", log.size(), testing::Sha256Of(log)});
  ASSERT_TRUE(up.ok());
  ASSERT_TRUE(s->logs->AppendChunk(up->upload_id, 0, std::string_view(log).substr(0, 200000)).ok());
  // Warm several pooled sessions, so that the outage leaves stale ones behind.
  {
    std::vector<std::thread> readers;
    for (int i = 0; i < 3; ++i) readers.emplace_back([&] { (void)s->tiles->GetMap("m1"); });
    for (auto& t : readers) t.join();
  }

  ASSERT_TRUE(pg.Run("pause"));
  auto commit = s->tiles->CommitJob(OneTile("job-2", 2));
  EXPECT_EQ(commit.status().code(), StatusCode::kUnavailable) << commit.status().ToString();
  EXPECT_NE(commit.status().message().find("postgres"), std::string::npos) << commit.status().message();
  EXPECT_EQ(s->tiles->GetMap("m1").status().code(), StatusCode::kUnavailable);
  EXPECT_EQ(s->jobs->Lease("w1", 60000).status().code(), StatusCode::kUnavailable);
  EXPECT_EQ(s->logs->AppendChunk(up->upload_id, 200000, std::string_view(log).substr(200000)).status().code(),
            StatusCode::kUnavailable);

  ASSERT_TRUE(pg.Run("resume"));
  // The very first calls succeed: stale sessions are replaced, not reported.
  auto map = s->tiles->GetMap("m1");
  ASSERT_TRUE(map.ok()) << map.status().ToString();
  EXPECT_EQ(map->map_version, 1u) << "the failed commit published nothing";
  EXPECT_FALSE(*s->tiles->IsJobApplied("m1", "job-2"));
  auto again = s->tiles->CommitJob(OneTile("job-2", 2));
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(*again, 2u);
  auto info = s->logs->GetUpload(up->upload_id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->durable_offset, 200000u);
  ASSERT_TRUE(s->logs->AppendChunk(up->upload_id, 200000, std::string_view(log).substr(200000)).ok());
  auto committed = s->logs->CommitUpload(up->upload_id);
  ASSERT_TRUE(committed.ok()) << committed.status().ToString();
  auto leased = s->jobs->Lease("w1", 60000);
  ASSERT_TRUE(leased.ok()) << leased.status().ToString();
  ASSERT_TRUE(leased->has_value());
  EXPECT_EQ((*leased)->log_id, "log-a");

  // A restart nobody saw (no call while it was down): every pooled session is dead, and still no
  // call fails.
  {
    std::vector<std::thread> readers;
    for (int i = 0; i < 3; ++i) readers.emplace_back([&] { (void)s->tiles->GetMap("m1"); });
    for (auto& t : readers) t.join();
  }
  ASSERT_TRUE(pg.Run("pause"));
  ASSERT_TRUE(pg.Run("resume"));
  for (int i = 0; i < 4; ++i) {
    auto m = s->tiles->GetMap("m1");
    EXPECT_TRUE(m.ok()) << "call " << i << ": " << m.status().ToString();
  }
  auto third = s->tiles->CommitJob(OneTile("job-3", 3));
  EXPECT_TRUE(third.ok()) << third.status().ToString();
}

}  // namespace
}  // namespace hdmap::storage
