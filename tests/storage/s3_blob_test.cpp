// Tile blobs in an S3-compatible object store (EmbeddedStoreConfig::blobs_s3), metadata in
// PostgreSQL: the deployment with nothing on a shared volume for tiles. Runs against the real
// servers the ctest fixtures "postgres" and "s3" start (OpenStack Swift with s3api, which checks
// SigV4 signatures): blobs under their documented keys, read by a second store instance with its
// own root, damage and loss detected on read, credentials checked at open, and an object-store
// outage failing a commit without publishing anything.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>

#include "hdmap/codec/tile_codec.hpp"
#include "s3.hpp"
#include "store_test_util.hpp"
#include "testing/tcp_proxy.hpp"

namespace hdmap::storage {
namespace {

using testing::MakeWrite;
using testing::TestMap;
namespace fs = std::filesystem;

// The test's own view of the bucket (the same client code, but keys spelled out here).
s3::Client Raw(const S3Config& c) { return s3::Client::Create(c).value(); }

std::string KeyOf(const std::string& blob) {
  const std::string sha = testing::Sha256Of(blob);
  return "maps/blobs/" + sha.substr(0, 2) + "/" + sha.substr(2);
}

JobCommit Commit(const std::string& job, std::vector<TileWrite> tiles) {
  JobCommit c;
  c.map_id = "m1";
  c.job_id = job;
  c.tiles = std::move(tiles);
  return c;
}

class S3BlobTest : public ::testing::Test {
 protected:
  EmbeddedStoreConfig Config(const std::string& root, const S3Config& s3) {
    EmbeddedStoreConfig c = testing::ConfigFor(root);
    c.database_url = db_.url();
    c.blobs_s3 = s3;
    return c;
  }
  ::hdmap::testing::PgDatabase db_;
  ::hdmap::testing::TempDir root_a_, root_b_;
};

TEST_F(S3BlobTest, TileBlobsLiveInTheBucketAndAnotherInstanceReadsThem) {
  const S3Config bucket = testing::TestBucket();
  auto a = OpenEmbeddedStore(Config(root_a_.path(), bucket));
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  HDMAP_ASSERT_OK(a->tiles->CreateMap(TestMap("m1")));
  JobCommit c;
  c.map_id = "m1";
  c.job_id = "job-1";
  c.tiles = {MakeWrite("m1", {0, 0}, 1), MakeWrite("m1", {1, 0}, 2)};
  auto v = a->tiles->CommitJob(c);
  ASSERT_TRUE(v.ok()) << v.status().ToString();

  // Each profile of each tile is one object under blobs/ab/cdef..., holding exactly the bytes.
  const s3::Client raw = Raw(bucket);
  for (const TileWrite& w : c.tiles) {
    for (const std::string* blob : {&w.exact_blob, &w.compact_blob}) {
      auto got = raw.Get(KeyOf(*blob), 1 << 30);
      ASSERT_TRUE(got.ok()) << KeyOf(*blob) << ": " << got.status().ToString();
      EXPECT_EQ(*got, *blob);
    }
  }
  // A large object (curl sends it with Expect: 100-continue) round-trips intact.
  std::string big = testing::LogBytes(5 << 20, 3);
  HDMAP_ASSERT_OK(raw.Put("maps/big", big, testing::Sha256Of(big)));
  auto big_back = raw.Get("maps/big", 6 << 20);
  ASSERT_TRUE(big_back.ok()) << big_back.status().ToString();
  EXPECT_TRUE(*big_back == big);
  EXPECT_EQ(raw.Get("maps/big", 1 << 20).status().code(), StatusCode::kResourceExhausted);
  // Nothing under the root's blobs/ but the temp folder: tiles need no shared volume.
  for (const auto& e : fs::recursive_directory_iterator(root_a_.path() + "/blobs")) {
    EXPECT_TRUE(e.is_directory()) << e.path();
  }

  // A second instance (another host: its own root) serves the same bytes.
  auto b = OpenEmbeddedStore(Config(root_b_.path(), bucket));
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  TileQuery q;
  q.map_id = "m1";
  auto listed = b->tiles->ListTiles(q);
  ASSERT_TRUE(listed.ok());
  ASSERT_EQ(listed->size(), 2u);
  for (int i = 0; i < 2; ++i) {
    auto exact = b->tiles->ReadTileBlob("m1", c.tiles[i].key, 0, 1);
    ASSERT_TRUE(exact.ok()) << exact.status().ToString();
    EXPECT_EQ(*exact, c.tiles[i].exact_blob);
    auto compact = b->tiles->ReadTileBlob("m1", c.tiles[i].key, 0, 2);
    ASSERT_TRUE(compact.ok()) << compact.status().ToString();
    EXPECT_EQ(*compact, c.tiles[i].compact_blob);
  }
}

TEST_F(S3BlobTest, ADamagedOrLostObjectIsDataLossNamingIt) {
  const S3Config bucket = testing::TestBucket();
  auto s = OpenEmbeddedStore(Config(root_a_.path(), bucket));
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));
  const TileWrite w = MakeWrite("m1", {0, 0}, 7);
  ASSERT_TRUE(s->tiles->CommitJob(Commit("job-1", {w})).ok());
  const s3::Client raw = Raw(bucket);

  std::string damaged = w.compact_blob;
  damaged[damaged.size() / 2] ^= 0x40;
  HDMAP_ASSERT_OK(raw.Put(KeyOf(w.compact_blob), damaged, testing::Sha256Of(damaged)));
  auto r = s->tiles->ReadTileBlob("m1", {0, 0}, 0, 2);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss) << r.status().ToString();
  EXPECT_NE(r.status().message().find("corrupt"), std::string::npos) << r.status().message();

  HDMAP_ASSERT_OK(raw.Put(KeyOf(w.compact_blob), damaged + "tail", testing::Sha256Of(damaged + "tail")));
  r = s->tiles->ReadTileBlob("m1", {0, 0}, 0, 2);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss) << r.status().ToString();

  HDMAP_ASSERT_OK(raw.Delete(KeyOf(w.exact_blob)));
  r = s->tiles->ReadTileBlob("m1", {0, 0}, 0, 1);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss) << r.status().ToString();
  EXPECT_NE(r.status().message().find(KeyOf(w.exact_blob)), std::string::npos) << r.status().message();
  EXPECT_NE(r.status().message().find("missing"), std::string::npos) << r.status().message();
}

TEST_F(S3BlobTest, CredentialsAndTheBucketAreCheckedAtOpen) {
  S3Config wrong = testing::TestBucket();
  wrong.secret_key = "not-the-secret";
  auto s = OpenEmbeddedStore(Config(root_a_.path(), wrong));
  ASSERT_EQ(s.status().code(), StatusCode::kPermissionDenied) << s.status().ToString();
  EXPECT_EQ(s.status().message().find("not-the-secret"), std::string::npos) << "the secret is never in messages";

  S3Config absent = testing::TestBucket();
  absent.create_bucket = false;
  s = OpenEmbeddedStore(Config(root_a_.path(), absent));
  ASSERT_EQ(s.status().code(), StatusCode::kFailedPrecondition) << s.status().ToString();
  EXPECT_NE(s.status().message().find(absent.bucket), std::string::npos) << s.status().message();

  S3Config bad = testing::TestBucket();
  bad.bucket = "Not_A_Bucket";
  EXPECT_EQ(OpenEmbeddedStore(Config(root_a_.path(), bad)).status().code(), StatusCode::kInvalidArgument);
  bad = testing::TestBucket("ftp://127.0.0.1:1");
  EXPECT_EQ(OpenEmbeddedStore(Config(root_a_.path(), bad)).status().code(), StatusCode::kInvalidArgument);
}

// The object store goes away between two commits: the commit fails UNAVAILABLE and publishes
// nothing (map version, tiles unchanged); once it is back, the same commit succeeds.
TEST_F(S3BlobTest, AnObjectStoreOutageFailsTheCommitAndPublishesNothing) {
  const std::string endpoint = testing::S3ServerFile("endpoint");
  ::hdmap::testing::TcpProxy proxy(std::stoi(endpoint.substr(endpoint.rfind(':') + 1)));
  S3Config via = testing::TestBucket("http://127.0.0.1:" + std::to_string(proxy.port()));
  via.attempts = 2;
  via.timeout_ms = 3000;
  auto s = OpenEmbeddedStore(Config(root_a_.path(), via));
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));
  ASSERT_TRUE(s->tiles->CommitJob(Commit("job-1", {MakeWrite("m1", {0, 0}, 1)})).ok());

  proxy.SetDown(true);
  const JobCommit second = Commit("job-2", {MakeWrite("m1", {0, 0}, 2), MakeWrite("m1", {3, 3}, 3)});
  auto failed = s->tiles->CommitJob(second);
  EXPECT_EQ(failed.status().code(), StatusCode::kUnavailable) << failed.status().ToString();
  auto map = s->tiles->GetMap("m1");
  ASSERT_TRUE(map.ok());
  EXPECT_EQ(map->map_version, 1u);
  EXPECT_FALSE(*s->tiles->IsJobApplied("m1", "job-2"));
  EXPECT_EQ(s->tiles->GetTileInfo("m1", {3, 3}).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(s->tiles->ReadTileBlob("m1", {0, 0}, 0, 2).status().code(), StatusCode::kUnavailable);

  proxy.SetDown(false);
  auto retried = s->tiles->CommitJob(second);
  ASSERT_TRUE(retried.ok()) << retried.status().ToString();
  EXPECT_EQ(*retried, 2u);
  auto blob = s->tiles->ReadTileBlob("m1", {3, 3}, 0, 2);
  ASSERT_TRUE(blob.ok()) << blob.status().ToString();
  EXPECT_EQ(*blob, second.tiles[1].compact_blob);
}

// An object store answering 500s (InternalError) or hanging: a few failed requests are retried
// with backoff and the commit succeeds; more than the attempts allow fail the commit UNAVAILABLE
// with the cause, nothing of it lands, reads fail UNAVAILABLE too; once the store answers again
// the same commit goes through and every tile decodes.
TEST_F(S3BlobTest, ServerErrorsAndTimeoutsAreRetriedThenFailUnavailableWithNothingHalfCommitted) {
  const std::string endpoint = testing::S3ServerFile("endpoint");
  ::hdmap::testing::TcpProxy proxy(std::stoi(endpoint.substr(endpoint.rfind(':') + 1)));
  S3Config via = testing::TestBucket("http://127.0.0.1:" + std::to_string(proxy.port()));
  via.attempts = 4;
  via.timeout_ms = 1500;
  auto s = OpenEmbeddedStore(Config(root_a_.path(), via));
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));

  // Three 500s: within the four attempts of the first PUT.
  proxy.FailHttpRequests(3);
  const JobCommit first = Commit("job-1", {MakeWrite("m1", {0, 0}, 1)});
  auto ok = s->tiles->CommitJob(first);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(proxy.http_errors_left(), 0);

  // 500s for longer than the attempts: UNAVAILABLE naming the status, nothing committed.
  proxy.FailHttpRequests(1000);
  const JobCommit second = Commit("job-2", {MakeWrite("m1", {0, 0}, 2), MakeWrite("m1", {3, 3}, 3)});
  auto failed = s->tiles->CommitJob(second);
  EXPECT_EQ(failed.status().code(), StatusCode::kUnavailable) << failed.status().ToString();
  EXPECT_NE(failed.status().message().find("500"), std::string::npos) << failed.status().message();
  EXPECT_EQ(s->tiles->GetMap("m1")->map_version, 1u);
  EXPECT_FALSE(*s->tiles->IsJobApplied("m1", "job-2"));
  EXPECT_EQ(s->tiles->GetTileInfo("m1", {3, 3}).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(s->tiles->ReadTileBlob("m1", {0, 0}, 0, 2).status().code(), StatusCode::kUnavailable);

  // A hung server: each attempt times out; UNAVAILABLE, nothing committed. (A second instance
  // with two attempts of 1 s, to keep the test short.)
  proxy.FailHttpRequests(0);
  S3Config quick = via;
  quick.attempts = 2;
  quick.timeout_ms = 1000;
  auto t = OpenEmbeddedStore(Config(root_b_.path(), quick));
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  proxy.SetStalled(true);
  const auto t0 = std::chrono::steady_clock::now();
  auto timed_out = t->tiles->CommitJob(second);
  const double waited_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(timed_out.status().code(), StatusCode::kUnavailable) << timed_out.status().ToString();
  EXPECT_GE(waited_s, 1.0) << "each attempt waits for its timeout";
  EXPECT_EQ(s->tiles->GetMap("m1")->map_version, 1u);
  EXPECT_FALSE(*s->tiles->IsJobApplied("m1", "job-2"));

  // Back: the same commit lands whole and every tile decodes from the bucket.
  proxy.SetStalled(false);
  auto retried = s->tiles->CommitJob(second);
  ASSERT_TRUE(retried.ok()) << retried.status().ToString();
  EXPECT_EQ(*retried, 2u);
  TileQuery q;
  q.map_id = "m1";
  const auto tiles = s->tiles->ListTiles(q);
  ASSERT_TRUE(tiles.ok());
  ASSERT_EQ(tiles->size(), 2u);
  for (const auto& t : *tiles) {
    for (int profile : {1, 2}) {
      auto blob = s->tiles->ReadTileBlob("m1", t.key, t.version, profile);
      ASSERT_TRUE(blob.ok()) << blob.status().ToString();
      EXPECT_TRUE(codec::DecodeTile(*blob).ok());
    }
  }
}

}  // namespace
}  // namespace hdmap::storage
