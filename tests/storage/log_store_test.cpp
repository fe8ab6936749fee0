// LogStore of the embedded store: resumable uploads, idempotent retries, hash verification at
// commit, duplicate logs, expiry.
#include <fcntl.h>
#include <gtest/gtest.h>

#include <sys/stat.h>
#include <thread>

#include <filesystem>
#include <fstream>

#include "store_test_util.hpp"

namespace hdmap::storage {
namespace {

using testing::LogBytes;
using testing::Sha256Of;
using testing::TestMap;
namespace fs = std::filesystem;

std::string ReadAll(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

class LogStoreTest : public testing::BackendTest {
 protected:
  void SetUp() override {
    auto s = OpenEmbeddedStore(StoreConfig(dir_.path(), nullptr, clock_.Fn()));
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    stores_ = *s;
    HDMAP_ASSERT_OK(stores_.tiles->CreateMap(TestMap("m1")));
  }
  UploadRequest Request(const std::string& log_id, const std::string& content) {
    UploadRequest r;
    r.log_id = log_id;
    r.vehicle_id = "veh-1";
    r.map_id = "m1";
    r.size_bytes = content.size();
    r.sha256_hex = Sha256Of(content);
    return r;
  }
  std::string PartPath(const std::string& upload_id) const {
    return (fs::path(dir_.path()) / "uploads" / (upload_id + ".part")).string();
  }
  // Sends [from, size) in chunks of `chunk`, checking every acknowledgement.
  void SendFrom(const std::string& id, const std::string& content, uint64_t from, size_t chunk) {
    for (uint64_t off = from; off < content.size(); off += chunk) {
      const std::string_view piece = std::string_view(content).substr(off, chunk);
      auto r = stores_.logs->AppendChunk(id, off, piece);
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      ASSERT_EQ(*r, off + piece.size());
    }
  }

  ::hdmap::testing::TempDir dir_;
  testing::FakeClock clock_;
  Stores stores_;
};

TEST_P(LogStoreTest, UploadCommitAndReadBack) {
  const std::string content = LogBytes(300'000, 1);
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  EXPECT_EQ(up->state, UploadState::kOpen);
  EXPECT_EQ(up->durable_offset, 0u);
  EXPECT_EQ(up->request.vehicle_id, "veh-1");
  EXPECT_TRUE(fs::exists(PartPath(up->upload_id)));  // created (and synced) before the id is handed out
  HDMAP_EXPECT_CODE(stores_.logs->CommitUpload(up->upload_id).status(), kFailedPrecondition);  // incomplete

  SendFrom(up->upload_id, content, 0, 64 * 1024);
  auto got = stores_.logs->GetUpload(up->upload_id);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->durable_offset, content.size());
  HDMAP_EXPECT_CODE(stores_.logs->LogPath("log-1").status(), kNotFound);  // not committed yet

  auto committed = stores_.logs->CommitUpload(up->upload_id);
  ASSERT_TRUE(committed.ok()) << committed.status().ToString();
  EXPECT_EQ(committed->state, UploadState::kCommitted);
  auto path = stores_.logs->LogPath("log-1");
  ASSERT_TRUE(path.ok());
  EXPECT_EQ(*path, (fs::path(dir_.path()) / "logs" / "log-1.hdlog").string());
  EXPECT_EQ(ReadAll(*path), content);
  EXPECT_FALSE(fs::exists(PartPath(up->upload_id)));
  // Idempotent commit; no more appends.
  EXPECT_EQ(stores_.logs->CommitUpload(up->upload_id)->state, UploadState::kCommitted);
  HDMAP_EXPECT_CODE(stores_.logs->AppendChunk(up->upload_id, 0, "x").status(), kFailedPrecondition);
}

TEST_P(LogStoreTest, ResumeRetriesAndBadChunks) {
  const std::string content = LogBytes(100'000, 2);
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok());
  const std::string& id = up->upload_id;
  ASSERT_EQ(*stores_.logs->AppendChunk(id, 0, std::string_view(content).substr(0, 40'000)), 40'000u);

  // Resume: the same log, hash and size give back the same upload and its durable offset.
  auto resumed = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(resumed.ok());
  EXPECT_EQ(resumed->upload_id, id);
  EXPECT_EQ(resumed->durable_offset, 40'000u);
  UploadRequest other = Request("log-1", LogBytes(100'000, 3));
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(other).status(), kFailedPrecondition);

  // A retried chunk is idempotent; one that overlaps and extends appends only the new part.
  EXPECT_EQ(*stores_.logs->AppendChunk(id, 0, std::string_view(content).substr(0, 40'000)), 40'000u);
  EXPECT_EQ(*stores_.logs->AppendChunk(id, 10'000, std::string_view(content).substr(10'000, 5'000)), 40'000u);
  EXPECT_EQ(*stores_.logs->AppendChunk(id, 30'000, std::string_view(content).substr(30'000, 20'000)), 50'000u);
  EXPECT_EQ(*stores_.logs->AppendChunk(id, 50'000, ""), 50'000u);

  std::string wrong(content.substr(20'000, 1000));
  wrong[10] ^= 0x55;
  HDMAP_EXPECT_CODE(stores_.logs->AppendChunk(id, 20'000, wrong).status(), kFailedPrecondition);  // conflicting
  HDMAP_EXPECT_CODE(stores_.logs->AppendChunk(id, 50'001, "abc").status(), kFailedPrecondition);  // gap
  HDMAP_EXPECT_CODE(stores_.logs->AppendChunk(id, 99'999, "ab").status(), kFailedPrecondition);   // beyond size
  HDMAP_EXPECT_CODE(stores_.logs->AppendChunk("up-none", 0, "ab").status(), kNotFound);
  EXPECT_EQ(stores_.logs->GetUpload(id)->durable_offset, 50'000u);

  SendFrom(id, content, 50'000, 7'777);
  ASSERT_TRUE(stores_.logs->CommitUpload(id).ok());
  EXPECT_EQ(ReadAll(*stores_.logs->LogPath("log-1")), content);
}

// Bytes beyond the acknowledged offset (a write interrupted before its acknowledgement) are never
// taken for data: the next append cuts them and continues at the durable offset.
TEST_P(LogStoreTest, AnUnacknowledgedTailIsDiscarded) {
  const std::string content = LogBytes(20'000, 4);
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok());
  ASSERT_TRUE(stores_.logs->AppendChunk(up->upload_id, 0, std::string_view(content).substr(0, 8'000)).ok());
  {
    std::ofstream f(PartPath(up->upload_id), std::ios::binary | std::ios::app);
    f << std::string(3'000, '\0');  // torn write after a crash: zeros the client never sent
  }
  EXPECT_EQ(stores_.logs->GetUpload(up->upload_id)->durable_offset, 8'000u);
  SendFrom(up->upload_id, content, 8'000, 5'000);
  ASSERT_TRUE(stores_.logs->CommitUpload(up->upload_id).ok());
  EXPECT_EQ(ReadAll(*stores_.logs->LogPath("log-1")), content);
}

TEST_P(LogStoreTest, AHashMismatchResetsTheUploadForAResend) {
  const std::string content = LogBytes(50'000, 5);
  std::string corrupted = content;
  corrupted[12'345] ^= 0x01;  // the client's bytes got damaged on the way
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok());
  SendFrom(up->upload_id, corrupted, 0, 10'000);
  auto r = stores_.logs->CommitUpload(up->upload_id);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss) << r.status().ToString();
  EXPECT_NE(r.status().message().find("reset to offset 0"), std::string::npos);
  auto info = stores_.logs->GetUpload(up->upload_id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->state, UploadState::kOpen);
  EXPECT_EQ(info->durable_offset, 0u);
  HDMAP_EXPECT_CODE(stores_.logs->LogPath("log-1").status(), kNotFound);
  SendFrom(up->upload_id, content, 0, 10'000);
  ASSERT_TRUE(stores_.logs->CommitUpload(up->upload_id).ok());
  EXPECT_EQ(ReadAll(*stores_.logs->LogPath("log-1")), content);
}

TEST_P(LogStoreTest, TheSameLogTwiceIsRecognisedAndNamesItsJob) {
  const std::string content = LogBytes(10'000, 6);
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok());
  SendFrom(up->upload_id, content, 0, 10'000);
  HDMAP_EXPECT_CODE(stores_.logs->SetUploadJob(up->upload_id, "job-x"), kFailedPrecondition);  // not committed
  ASSERT_TRUE(stores_.logs->CommitUpload(up->upload_id).ok());

  auto dup = stores_.logs->BeginUpload(Request("log-1", content));
  EXPECT_EQ(dup.status().code(), StatusCode::kAlreadyExists);
  EXPECT_NE(dup.status().message().find("not recorded yet"), std::string::npos) << dup.status().message();

  auto job = stores_.jobs->Enqueue("m1", "log-1", "veh-1");
  ASSERT_TRUE(job.ok());
  HDMAP_EXPECT_CODE(stores_.logs->SetUploadJob(up->upload_id, "job-none"), kNotFound);
  HDMAP_ASSERT_OK(stores_.logs->SetUploadJob(up->upload_id, job->job_id));
  HDMAP_ASSERT_OK(stores_.logs->SetUploadJob(up->upload_id, job->job_id));  // idempotent
  EXPECT_EQ(stores_.logs->GetUpload(up->upload_id)->job_id, job->job_id);
  dup = stores_.logs->BeginUpload(Request("log-1", content));
  EXPECT_EQ(dup.status().code(), StatusCode::kAlreadyExists);
  EXPECT_NE(dup.status().message().find(job->job_id), std::string::npos) << dup.status().message();
  // The same log id with other content is a different error: it cannot be stored twice.
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(Request("log-1", LogBytes(10'000, 7))).status(), kFailedPrecondition);
}

TEST_P(LogStoreTest, AbandonedUploadsExpire) {
  const std::string a = LogBytes(5'000, 8), b = LogBytes(5'000, 9);
  auto ua = stores_.logs->BeginUpload(Request("log-a", a));
  ASSERT_TRUE(ua.ok());
  ASSERT_TRUE(stores_.logs->AppendChunk(ua->upload_id, 0, std::string_view(a).substr(0, 1'000)).ok());
  clock_.AdvanceMs(60'000);
  auto ub = stores_.logs->BeginUpload(Request("log-b", b));
  ASSERT_TRUE(ub.ok());
  // A stray part file with no upload (an expiry interrupted before the removal), old enough.
  const std::string stray = (fs::path(dir_.path()) / "uploads" / "up-stray.part").string();
  std::ofstream(stray) << "left over";
  const int64_t two_hours_ago = *clock_.now - 7'200'000'000'000LL;  // in the store's clock
  const struct timespec times[2] = {{two_hours_ago / 1'000'000'000, 0}, {two_hours_ago / 1'000'000'000, 0}};
  ASSERT_EQ(::utimensat(AT_FDCWD, stray.c_str(), times, 0), 0);

  auto n = stores_.logs->ExpireUploads(*clock_.now - 30'000'000'000LL);  // idle for more than 30 s
  ASSERT_TRUE(n.ok()) << n.status().ToString();
  EXPECT_EQ(*n, 1u);
  EXPECT_EQ(stores_.logs->GetUpload(ua->upload_id)->state, UploadState::kExpired);
  EXPECT_FALSE(fs::exists(PartPath(ua->upload_id)));
  EXPECT_FALSE(fs::exists(stray));
  EXPECT_EQ(stores_.logs->GetUpload(ub->upload_id)->state, UploadState::kOpen);
  EXPECT_TRUE(fs::exists(PartPath(ub->upload_id)));
  HDMAP_EXPECT_CODE(stores_.logs->AppendChunk(ua->upload_id, 1'000, "x").status(), kFailedPrecondition);
  HDMAP_EXPECT_CODE(stores_.logs->CommitUpload(ua->upload_id).status(), kFailedPrecondition);

  // The log can be uploaded again, as a new upload.
  auto again = stores_.logs->BeginUpload(Request("log-a", a));
  ASSERT_TRUE(again.ok());
  EXPECT_NE(again->upload_id, ua->upload_id);
  SendFrom(again->upload_id, a, 0, 4'096);
  ASSERT_TRUE(stores_.logs->CommitUpload(again->upload_id).ok());
}

TEST_P(LogStoreTest, CheckpointsStayWithinTheDurableBytesAndEndWithTheUpload) {
  const std::string content = LogBytes(30'000, 11);
  auto up = stores_.logs->BeginUpload(Request("log-c", content));
  ASSERT_TRUE(up.ok());
  const std::string id = up->upload_id;
  auto none = stores_.logs->LoadUploadCheckpoint(id);
  ASSERT_TRUE(none.ok()) << none.status().ToString();
  EXPECT_EQ(none->offset, 0u);
  EXPECT_TRUE(none->state.empty());
  HDMAP_EXPECT_CODE(stores_.logs->LoadUploadCheckpoint("up-none").status(), kNotFound);

  SendFrom(id, content.substr(0, 10'000), 0, 5'000);
  HDMAP_EXPECT_CODE(stores_.logs->SaveUploadCheckpoint(id, {10'001, "beyond"}), kFailedPrecondition);
  HDMAP_EXPECT_CODE(stores_.logs->SaveUploadCheckpoint(id, {100, std::string(kMaxUploadCheckpointBytes + 1, 'x')}),
                    kInvalidArgument);
  const std::string state("state\0with bytes", 16);
  HDMAP_ASSERT_OK(stores_.logs->SaveUploadCheckpoint(id, {9'000, state}));
  HDMAP_ASSERT_OK(stores_.logs->SaveUploadCheckpoint(id, {10'000, state + "2"}));  // replaces
  auto got = stores_.logs->LoadUploadCheckpoint(id);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->offset, 10'000u);
  EXPECT_EQ(got->state, state + "2");

  // A store reopened (a restarted server) still has it.
  stores_ = {};
  auto reopened = OpenEmbeddedStore(StoreConfig(dir_.path(), nullptr, clock_.Fn()));
  ASSERT_TRUE(reopened.ok()) << reopened.status().ToString();
  stores_ = *reopened;
  EXPECT_EQ(stores_.logs->LoadUploadCheckpoint(id)->offset, 10'000u);

  // Damaged bytes reset the upload, and its checkpoint with it.
  std::string corrupted = content;
  corrupted[20'000] ^= 0x01;
  SendFrom(id, corrupted, 10'000, 5'000);
  HDMAP_EXPECT_CODE(stores_.logs->CommitUpload(id).status(), kDataLoss);
  EXPECT_EQ(stores_.logs->LoadUploadCheckpoint(id)->offset, 0u);
  EXPECT_TRUE(stores_.logs->LoadUploadCheckpoint(id)->state.empty());

  // Committed: the checkpoint is gone and no other can be saved.
  SendFrom(id, content, 0, 10'000);
  HDMAP_ASSERT_OK(stores_.logs->SaveUploadCheckpoint(id, {30'000, state}));
  ASSERT_TRUE(stores_.logs->CommitUpload(id).ok());
  EXPECT_TRUE(stores_.logs->LoadUploadCheckpoint(id)->state.empty());
  HDMAP_EXPECT_CODE(stores_.logs->SaveUploadCheckpoint(id, {30'000, state}), kFailedPrecondition);
}

TEST_P(LogStoreTest, RequestsAreValidated) {
  const std::string content = LogBytes(100, 10);
  UploadRequest r = Request("log-1", content);
  r.log_id = "../escape";
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(r).status(), kInvalidArgument);
  r = Request(".hidden", content);
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(r).status(), kInvalidArgument);
  r = Request("log-1", content);
  r.size_bytes = 0;
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(r).status(), kInvalidArgument);
  r = Request("log-1", content);
  r.sha256_hex = "abc";
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(r).status(), kInvalidArgument);
  r = Request("log-1", content);
  r.map_id = "nope";
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(r).status(), kNotFound);
  r = Request("log-1", content);
  r.size_bytes = 1ull << 40;  // above the default 64 GiB limit
  HDMAP_EXPECT_CODE(stores_.logs->BeginUpload(r).status(), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.logs->GetUpload("up-none").status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.logs->GetUpload("").status(), kInvalidArgument);
}

// Vehicles retrying BeginUpload of one log through two instances (two replicas) at once: one
// upload, every caller gets its id (no constraint error from two inserts of the same open log).
TEST_P(LogStoreTest, ConcurrentBeginsOfOneLogFromTwoInstancesShareOneUpload) {
  auto second = OpenEmbeddedStore(StoreConfig(dir_.path(), nullptr, clock_.Fn()));
  ASSERT_TRUE(second.ok()) << second.status().ToString();
  for (int round = 0; round < 5; ++round) {
    const std::string content = testing::LogBytes(1000 + round, 40 + round);
    const UploadRequest r = Request(testing::Num("race-log-", round), content);
    std::vector<Result<UploadInfo>> got(6, Status::Internal("not run"));
    std::vector<std::thread> threads;
    for (size_t i = 0; i < got.size(); ++i) {
      threads.emplace_back([&, i] { got[i] = (i % 2 == 0 ? *stores_.logs : *second->logs).BeginUpload(r); });
    }
    for (auto& t : threads) t.join();
    for (const auto& g : got) {
      ASSERT_TRUE(g.ok()) << "round " << round << ": " << g.status().ToString();
      EXPECT_EQ(g->upload_id, got[0]->upload_id);
    }
    auto info = second->logs->GetUpload(got[0]->upload_id);
    ASSERT_TRUE(info.ok()) << info.status().ToString();
    EXPECT_EQ(info->state, UploadState::kOpen);
  }
}

INSTANTIATE_TEST_SUITE_P(Backends, LogStoreTest, testing::kBackends, testing::BackendName);

}  // namespace
}  // namespace hdmap::storage
