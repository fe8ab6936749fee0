// Durability ordering, checked on a hooked file layer: fsyncs of data and directory happen before
// each acknowledgement, blobs are durable before the commit that names them, and a full disk
// gives RESOURCE_EXHAUSTED without losing anything already acknowledged.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <thread>

#include "store_test_util.hpp"

namespace hdmap::storage {
namespace {

using testing::FsEvent;
using testing::HookedFs;
using testing::LogBytes;
using testing::MakeWrite;
using testing::Sha256Of;
using testing::TestMap;
namespace fs = std::filesystem;

std::string Dirname(const std::string& p) { return fs::path(p).parent_path().string(); }

// Index of the first event at or after `from` matching op and path (-1 if none).
int Find(const std::vector<FsEvent>& ev, const std::string& op, const std::string& path, int from = 0) {
  for (int i = from; i < static_cast<int>(ev.size()); ++i) {
    if (ev[i].op == op && ev[i].path == path && ev[i].ok) return i;
  }
  return -1;
}
int FindLast(const std::vector<FsEvent>& ev, const std::string& op, const std::string& path) {
  for (int i = static_cast<int>(ev.size()) - 1; i >= 0; --i) {
    if (ev[i].op == op && ev[i].path == path) return i;
  }
  return -1;
}

class DurabilityTest : public ::testing::Test {
 protected:
  void SetUp() override { Open(true); }
  void Open(bool fsync) {
    stores_ = {};
    fs_ = std::make_shared<HookedFs>();
    EmbeddedStoreConfig c = testing::ConfigFor(dir_.path(), fs_);
    c.fsync = fsync;
    auto s = OpenEmbeddedStore(c);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    stores_ = *s;
    auto m = stores_.tiles->CreateMap(TestMap("m1"));
    ASSERT_TRUE(m.ok() || m.code() == StatusCode::kAlreadyExists);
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
  std::string Root(const std::string& rel) const { return (fs::path(dir_.path()) / rel).string(); }

  ::hdmap::testing::TempDir dir_;
  std::shared_ptr<HookedFs> fs_;
  Stores stores_;
};

TEST_F(DurabilityTest, UploadChunksAreAcknowledgedOnlyAfterTheirFsync) {
  const std::string content = LogBytes(256 * 1024, 1);
  fs_->Clear();
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  const std::string part = Root("uploads/" + up->upload_id + ".part");
  {
    // The part file is created, synced, and its directory entry synced before the id is returned.
    const auto ev = fs_->Events();
    const int open = Find(ev, "open", part);
    const int sync = Find(ev, "sync", part, open);
    const int dir = Find(ev, "syncdir", Root("uploads"), sync);
    EXPECT_GE(open, 0);
    EXPECT_GT(sync, open);
    EXPECT_GT(dir, sync);
  }

  // At the moment each data fsync completes, the store must not have acknowledged the bytes yet
  // (the durable offset it reports is still the previous one).
  uint64_t acked = 0;
  std::vector<uint64_t> offset_seen_at_sync;
  fs_->hook = [&](const FsEvent& e, bool after) {
    if (after && e.op == "sync" && e.path == part) {
      offset_seen_at_sync.push_back(stores_.logs->GetUpload(up->upload_id)->durable_offset);
    }
  };
  const size_t kChunk = 40'000;
  for (uint64_t off = 0; off < content.size(); off += kChunk) {
    fs_->Clear();
    offset_seen_at_sync.clear();
    const std::string_view piece = std::string_view(content).substr(off, kChunk);
    auto r = stores_.logs->AppendChunk(up->upload_id, off, piece);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    const auto ev = fs_->Events();
    const int append = Find(ev, "append", part);
    const int sync = FindLast(ev, "sync", part);
    ASSERT_GE(append, 0) << "chunk at " << off;
    EXPECT_EQ(ev[append].bytes, piece.size());
    EXPECT_GT(sync, append) << "the data fsync must follow the write";
    EXPECT_LT(FindLast(ev, "append", part), sync) << "nothing written after the last fsync";
    ASSERT_EQ(offset_seen_at_sync.size(), 1u);
    EXPECT_EQ(offset_seen_at_sync[0], acked) << "acknowledged before the fsync completed";
    acked = *r;
  }
  // A retried chunk writes nothing: its bytes are already durable.
  fs_->Clear();
  ASSERT_EQ(*stores_.logs->AppendChunk(up->upload_id, 0, std::string_view(content).substr(0, kChunk)), acked);
  EXPECT_EQ(Find(fs_->Events(), "append", part), -1);

  // Commit: rename into logs/ and both directories synced before the upload is reported committed.
  std::vector<UploadState> state_seen_at_dirsync;
  fs_->hook = [&](const FsEvent& e, bool after) {
    if (after && e.op == "syncdir" && e.path == Root("logs")) {
      state_seen_at_dirsync.push_back(stores_.logs->GetUpload(up->upload_id)->state);
    }
  };
  fs_->Clear();
  auto committed = stores_.logs->CommitUpload(up->upload_id);
  ASSERT_TRUE(committed.ok()) << committed.status().ToString();
  fs_->hook = nullptr;
  const auto ev = fs_->Events();
  const int rename = Find(ev, "rename", part);
  ASSERT_GE(rename, 0);
  EXPECT_EQ(ev[rename].to, Root("logs/log-1.hdlog"));
  EXPECT_GT(Find(ev, "syncdir", Root("logs"), rename), rename);
  EXPECT_GT(Find(ev, "syncdir", Root("uploads"), rename), rename);
  ASSERT_EQ(state_seen_at_dirsync.size(), 1u);
  EXPECT_EQ(state_seen_at_dirsync[0], UploadState::kOpen);
}

// The orphan sweeper against a commit that reuses an old orphan blob (a retried job): the reuse
// refreshes the file's time, so a sweep running between the reuse and the commit's rows spares
// it, and the commit's tiles read back intact.
TEST_F(DurabilityTest, ASweepBetweenABlobsReuseAndItsCommitSparesIt) {
  TileWrite w = MakeWrite("m1", {2, 2}, 4);
  w.base_version = 9;  // ABORTED after the blobs were written: two orphans
  JobCommit c{"m1", "job-1", {w}, std::nullopt, std::nullopt};
  HDMAP_EXPECT_CODE(stores_.tiles->CommitJob(c).status(), kAborted);
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));  // older than the 1 s grace
  std::optional<Result<BlobSweep>> during;
  std::string reused;
  fs_->hook = [&](const FsEvent& e, bool after) {
    if (!after || e.op != "touch" || during) return;
    reused = e.path;
    during = stores_.tiles->SweepOrphanBlobs(1'000'000'000, false);
  };
  c.tiles[0].base_version = 0;
  auto v = stores_.tiles->CommitJob(c);
  fs_->hook = nullptr;
  ASSERT_TRUE(v.ok()) << v.status().ToString();
  ASSERT_TRUE(during.has_value()) << "the commit reused an intact blob";
  ASSERT_TRUE(during->ok()) << during->status().ToString();
  EXPECT_LE((*during)->deleted, 1u) << "the reused blob is spared (the other may go and be rewritten)";
  EXPECT_TRUE(fs::exists(reused));
  for (int profile : {1, 2}) {
    auto blob = stores_.tiles->ReadTileBlob("m1", {2, 2}, 1, profile);
    ASSERT_TRUE(blob.ok()) << blob.status().ToString();
    EXPECT_EQ(*blob, profile == 1 ? w.exact_blob : w.compact_blob);
  }
}

TEST_F(DurabilityTest, BlobsAreDurableBeforeTheCommitThatNamesThem) {
  ASSERT_TRUE(stores_.tiles->CommitJob({"m1", "job-0", {MakeWrite("m1", {5, 5}, 9)}, std::nullopt, std::nullopt}).ok());
  JobCommit c{"m1", "job-1", {MakeWrite("m1", {0, 0}, 1), MakeWrite("m1", {1, 0}, 2)}, std::nullopt, std::nullopt};
  std::mutex mu;  // the blobs of a commit are written on several threads
  std::vector<uint64_t> version_seen;
  fs_->hook = [&](const FsEvent&, bool after) {
    if (!after) return;
    const uint64_t v = stores_.tiles->GetMap("m1")->map_version;
    std::lock_guard<std::mutex> l(mu);
    version_seen.push_back(v);
  };
  fs_->Clear();
  auto v = stores_.tiles->CommitJob(c);
  fs_->hook = nullptr;
  ASSERT_TRUE(v.ok()) << v.status().ToString();
  EXPECT_EQ(*v, 2u);
  // Every file operation of the commit happened while the map still showed the old version.
  ASSERT_FALSE(version_seen.empty());
  for (uint64_t seen : version_seen) EXPECT_EQ(seen, 1u);

  const auto ev = fs_->Events();
  for (const TileWrite& w : c.tiles) {
    for (const std::string* blob : {&w.exact_blob, &w.compact_blob}) {
      const std::string sha = Sha256Of(*blob);
      const std::string target = Root("blobs/" + sha.substr(0, 2) + "/" + sha.substr(2));
      int rename = -1;
      for (int i = 0; i < static_cast<int>(ev.size()); ++i) {
        if (ev[i].op == "rename" && ev[i].to == target) rename = i;
      }
      ASSERT_GE(rename, 0) << target;
      const std::string tmp = ev[rename].path;
      EXPECT_EQ(Dirname(tmp), Root("blobs/tmp"));
      const int append = Find(ev, "append", tmp);
      const int sync = Find(ev, "sync", tmp, append);
      EXPECT_GE(append, 0);
      EXPECT_GT(sync, append) << "blob fsync before its rename";
      EXPECT_LT(sync, rename);
      EXPECT_GT(Find(ev, "syncdir", Dirname(target), rename), rename) << "directory fsync after the rename";
      EXPECT_TRUE(fs::exists(target));
    }
  }
}

TEST_F(DurabilityTest, WithFsyncOffNothingIsSynced) {
  Open(false);
  fs_->Clear();
  const std::string content = LogBytes(10'000, 2);
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok());
  ASSERT_TRUE(stores_.logs->AppendChunk(up->upload_id, 0, content).ok());
  ASSERT_TRUE(stores_.logs->CommitUpload(up->upload_id).ok());
  ASSERT_TRUE(stores_.tiles->CommitJob({"m1", "job-1", {MakeWrite("m1", {0, 0}, 1)}, std::nullopt, std::nullopt}).ok());
  for (const FsEvent& e : fs_->Events()) EXPECT_TRUE(e.op != "sync" && e.op != "syncdir") << e.op << " " << e.path;
}

TEST_F(DurabilityTest, AFullDiskDuringAnUploadLosesNothingAcknowledged) {
  const std::string content = LogBytes(200'000, 3);
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(up.ok());
  const std::string id = up->upload_id;
  const std::string part = Root("uploads/" + id + ".part");
  ASSERT_EQ(*stores_.logs->AppendChunk(id, 0, std::string_view(content).substr(0, 64'000)), 64'000u);

  // The disk fills in the middle of the next chunk: write(2) stores part of it, then ENOSPC.
  fs_->space_left = 10'000;
  auto r = stores_.logs->AppendChunk(id, 64'000, std::string_view(content).substr(64'000, 64'000));
  EXPECT_EQ(r.status().code(), StatusCode::kResourceExhausted) << r.status().ToString();
  EXPECT_EQ(stores_.logs->GetUpload(id)->durable_offset, 64'000u);
  // ENOSPC reported by fdatasync (delayed allocation) instead of write.
  fs_->space_left = -1;
  fs_->fail_syncs = 1;
  r = stores_.logs->AppendChunk(id, 64'000, std::string_view(content).substr(64'000, 64'000));
  EXPECT_EQ(r.status().code(), StatusCode::kResourceExhausted) << r.status().ToString();
  EXPECT_EQ(stores_.logs->GetUpload(id)->durable_offset, 64'000u);
  {
    std::ifstream f(part, std::ios::binary);
    std::string stored((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
    ASSERT_GE(stored.size(), 64'000u);
    EXPECT_EQ(stored.substr(0, 64'000), content.substr(0, 64'000));
  }

  // A restart: the acknowledged bytes are all there.
  Open(true);
  auto info = stores_.logs->GetUpload(id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->durable_offset, 64'000u);
  // Space is back: the client resends from the durable offset and the log commits intact.
  for (uint64_t off = 64'000; off < content.size(); off += 64'000) {
    ASSERT_TRUE(stores_.logs->AppendChunk(id, off, std::string_view(content).substr(off, 64'000)).ok());
  }
  auto committed = stores_.logs->CommitUpload(id);
  ASSERT_TRUE(committed.ok()) << committed.status().ToString();
  std::ifstream f(*stores_.logs->LogPath("log-1"), std::ios::binary);
  EXPECT_EQ(std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>()), content);
}

TEST_F(DurabilityTest, AFullDiskWhenStartingAnUploadIsRetryable) {
  const std::string content = LogBytes(1'000, 4);
  fs_->fail_syncs = 1;
  auto up = stores_.logs->BeginUpload(Request("log-1", content));
  EXPECT_EQ(up.status().code(), StatusCode::kResourceExhausted) << up.status().ToString();
  auto again = stores_.logs->BeginUpload(Request("log-1", content));
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  ASSERT_TRUE(stores_.logs->AppendChunk(again->upload_id, 0, content).ok());
  ASSERT_TRUE(stores_.logs->CommitUpload(again->upload_id).ok());
}

TEST_F(DurabilityTest, AFullDiskDuringACommitChangesNothing) {
  const TileWrite first = MakeWrite("m1", {0, 0}, 1);
  ASSERT_TRUE(stores_.tiles->CommitJob({"m1", "job-1", {first}, std::nullopt, std::nullopt}).ok());
  const JobCommit c{
      "m1", "job-2", {MakeWrite("m1", {0, 0}, 2), MakeWrite("m1", {1, 0}, 3)}, std::nullopt, std::nullopt};
  auto expect_unchanged = [&] {
    EXPECT_EQ(stores_.tiles->GetMap("m1")->map_version, 1u);
    EXPECT_FALSE(*stores_.tiles->IsJobApplied("m1", "job-2"));
    EXPECT_EQ(*stores_.tiles->ReadTileBlob("m1", {0, 0}, 0, 1), first.exact_blob);
    HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", {1, 0}).status(), kNotFound);
    EXPECT_TRUE(fs::is_empty(Root("blobs/tmp")));  // failed blob writes leave no temp files
  };
  fs_->space_left = static_cast<int64_t>(c.tiles[0].exact_blob.size() + c.tiles[0].compact_blob.size() / 2);
  auto r = stores_.tiles->CommitJob(c);
  EXPECT_EQ(r.status().code(), StatusCode::kResourceExhausted) << r.status().ToString();
  expect_unchanged();
  fs_->space_left = -1;
  fs_->fail_syncs = 1;
  r = stores_.tiles->CommitJob(c);
  EXPECT_EQ(r.status().code(), StatusCode::kResourceExhausted) << r.status().ToString();
  expect_unchanged();

  auto ok = stores_.tiles->CommitJob(c);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(*ok, 2u);
  EXPECT_EQ(*stores_.tiles->ReadTileBlob("m1", {1, 0}, 0, 2), c.tiles[1].compact_blob);
}

}  // namespace
}  // namespace hdmap::storage
