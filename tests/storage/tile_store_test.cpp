// TileStore of the embedded store: maps, versions, atomic commits, queries, blob integrity.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <thread>

#include "schema.hpp"  // kPostgresSchemaVersion (storage/src)
#include "store_test_util.hpp"

namespace hdmap::storage {
namespace {

using core::TileKey;
using testing::DeleteWrite;
using testing::MakeTile;
using testing::MakeWrite;
using testing::TestMap;
namespace fs = std::filesystem;

class TileStoreTest : public testing::BackendTest {
 protected:
  void SetUp() override {
    auto s = OpenEmbeddedStore(StoreConfig(dir_.path()));
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    stores_ = *s;
    HDMAP_ASSERT_OK(stores_.tiles->CreateMap(TestMap("m1")));
  }

  uint64_t Commit(const std::string& job, std::vector<TileWrite> tiles, std::optional<ChangeReport> report = {}) {
    JobCommit c;
    c.map_id = "m1";
    c.job_id = job;
    c.tiles = std::move(tiles);
    c.report = std::move(report);
    auto r = stores_.tiles->CommitJob(c);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? *r : 0;
  }

  std::string BlobFile(const std::string& blob) const {
    const std::string sha = testing::Sha256Of(blob);
    return (fs::path(dir_.path()) / "blobs" / sha.substr(0, 2) / sha.substr(2)).string();
  }

  ::hdmap::testing::TempDir dir_;
  Stores stores_;
};

TEST_P(TileStoreTest, MapsAreCreatedOnceAndValidated) {
  auto m = stores_.tiles->GetMap("m1");
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  EXPECT_EQ(m->map_version, 0u);
  EXPECT_EQ(m->tile_config.tile_size, 64.0);
  EXPECT_EQ(m->tile_config.ndt_resolutions, (std::vector<double>{2.0, 1.0}));
  EXPECT_EQ(m->tile_config.evidence_resolution, 0.5);
  EXPECT_EQ(m->projector_yaml, TestMap("m1").projector_yaml);
  EXPECT_GT(m->created_ns, 0);

  HDMAP_EXPECT_CODE(stores_.tiles->CreateMap(TestMap("m1")), kAlreadyExists);
  HDMAP_EXPECT_CODE(stores_.tiles->CreateMap(TestMap("bad/id")), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.tiles->CreateMap(TestMap("")), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.tiles->CreateMap(TestMap(std::string(65, 'a'))), kInvalidArgument);
  MapInfo bad = TestMap("m2");
  bad.tile_config.ndt_resolutions = {3.0};  // does not divide 64 m
  HDMAP_EXPECT_CODE(stores_.tiles->CreateMap(bad), kInvalidArgument);
  bad = TestMap("m2");
  bad.confirmations_k = 0;
  HDMAP_EXPECT_CODE(stores_.tiles->CreateMap(bad), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.tiles->GetMap("nope").status(), kNotFound);

  MapInfo m2 = TestMap("m0");
  m2.tile_config.tile_size = 32.0;
  m2.tile_config.ndt_resolutions = {4.0};
  HDMAP_ASSERT_OK(stores_.tiles->CreateMap(m2));
  auto all = stores_.tiles->ListMaps();
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 2u);
  EXPECT_EQ((*all)[0].map_id, "m0");
  EXPECT_EQ((*all)[0].tile_config.ndt_resolutions, (std::vector<double>{4.0}));
  EXPECT_EQ((*all)[1].map_id, "m1");

  HDMAP_ASSERT_OK(stores_.tiles->UpdateMapSettings("m1", ReviewPolicy::kReview, 3));
  m = stores_.tiles->GetMap("m1");
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(m->review_policy, ReviewPolicy::kReview);
  EXPECT_EQ(m->confirmations_k, 3u);
  HDMAP_EXPECT_CODE(stores_.tiles->UpdateMapSettings("m1", ReviewPolicy::kReview, 0), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.tiles->UpdateMapSettings("nope", ReviewPolicy::kReview, 1), kNotFound);
}

TEST_P(TileStoreTest, VersionsAreMonotonicAndEveryCommitAdvancesTheMapVersion) {
  const TileKey a{0, 0}, b{1, 0}, c{-1, 2};
  EXPECT_EQ(Commit("job-1", {MakeWrite("m1", a, 1), MakeWrite("m1", b, 2)}), 1u);
  EXPECT_EQ(Commit("job-2", {MakeWrite("m1", a, 3)}), 2u);
  EXPECT_EQ(Commit("job-3", {MakeWrite("m1", a, 4), MakeWrite("m1", c, 5)}), 3u);
  EXPECT_EQ(Commit("job-4", {}), 4u);  // a commit with no tiles still takes a map version
  EXPECT_EQ(stores_.tiles->GetMap("m1")->map_version, 4u);

  auto ia = stores_.tiles->GetTileInfo("m1", a);
  ASSERT_TRUE(ia.ok()) << ia.status().ToString();
  EXPECT_EQ(ia->version, 3u);
  EXPECT_EQ(ia->map_version, 3u);
  EXPECT_EQ(ia->job_id, "job-3");
  EXPECT_FALSE(ia->deleted);
  for (uint64_t v = 1; v <= 3; ++v) {
    auto info = stores_.tiles->GetTileInfo("m1", a, v);
    ASSERT_TRUE(info.ok());
    EXPECT_EQ(info->version, v);
    EXPECT_EQ(info->job_id, "job-" + std::to_string(v));  // every version records its job
  }
  auto ib = stores_.tiles->GetTileInfo("m1", b);
  ASSERT_TRUE(ib.ok());
  EXPECT_EQ(ib->version, 1u);
  EXPECT_EQ(ib->job_id, "job-1");
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", a, 4).status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", {9, 9}).status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("nope", a).status(), kNotFound);
}

TEST_P(TileStoreTest, BlobsRoundTripWithTheirContentHashes) {
  const TileKey k{2, -3};
  const TileWrite w = MakeWrite("m1", k, 7);
  Commit("job-1", {w});
  auto info = stores_.tiles->GetTileInfo("m1", k);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->exact_hash, codec::ContentHash(w.exact_blob));
  EXPECT_EQ(info->compact_hash, codec::ContentHash(w.compact_blob));
  EXPECT_EQ(info->exact_bytes, w.exact_blob.size());
  EXPECT_EQ(info->compact_bytes, w.compact_blob.size());

  auto exact = stores_.tiles->ReadTileBlob("m1", k, 1, 1);
  ASSERT_TRUE(exact.ok()) << exact.status().ToString();
  EXPECT_EQ(*exact, w.exact_blob);
  auto compact = stores_.tiles->ReadTileBlob("m1", k, 0, 2);
  ASSERT_TRUE(compact.ok());
  EXPECT_EQ(*compact, w.compact_blob);
  auto decoded = codec::DecodeTile(*exact);
  ASSERT_TRUE(decoded.ok());
  EXPECT_TRUE(decoded->tile.Equals(MakeTile(k, 7)));
  HDMAP_EXPECT_CODE(stores_.tiles->ReadTileBlob("m1", k, 1, 3).status(), kInvalidArgument);

  // Layout: blobs/ab/cdef... named by the SHA-256 of the bytes (S3: s3_blob_test).
  if (!BlobFiles()) return;
  std::ifstream f(BlobFile(w.exact_blob), std::ios::binary);
  ASSERT_TRUE(f.good());
  std::string on_disk((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  EXPECT_EQ(on_disk, w.exact_blob);
}

TEST_P(TileStoreTest, IdenticalContentSharesOneBlobFile) {
  if (!BlobFiles()) GTEST_SKIP() << "blob files only; objects in S3: s3_blob_test";
  const TileKey k{0, 0};
  const TileWrite w = MakeWrite("m1", k, 1);
  Commit("job-1", {w});
  Commit("job-2", {MakeWrite("m1", k, 2)});
  Commit("job-3", {w});  // back to the first content
  size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(dir_.path()) / "blobs")) {
    if (e.is_regular_file()) ++files;
  }
  EXPECT_EQ(files, 4u);  // 2 contents x 2 profiles
  auto v1 = stores_.tiles->ReadTileBlob("m1", k, 1, 1);
  auto v3 = stores_.tiles->ReadTileBlob("m1", k, 3, 1);
  ASSERT_TRUE(v1.ok() && v3.ok());
  EXPECT_EQ(*v1, *v3);
}

TEST_P(TileStoreTest, AJobIsAppliedAtMostOnce) {
  const TileKey k{0, 0};
  Commit("job-1", {MakeWrite("m1", k, 1)});
  auto applied = stores_.tiles->IsJobApplied("m1", "job-1");
  ASSERT_TRUE(applied.ok());
  EXPECT_TRUE(*applied);
  EXPECT_FALSE(*stores_.tiles->IsJobApplied("m1", "job-2"));
  HDMAP_EXPECT_CODE(stores_.tiles->IsJobApplied("nope", "job-1").status(), kNotFound);

  JobCommit again;
  again.map_id = "m1";
  again.job_id = "job-1";
  again.tiles = {MakeWrite("m1", k, 2), MakeWrite("m1", {1, 1}, 3)};
  auto r = stores_.tiles->CommitJob(again);
  ASSERT_EQ(r.status().code(), StatusCode::kAlreadyExists) << r.status().ToString();
  EXPECT_NE(r.status().message().find("map version 1"), std::string::npos) << r.status().message();
  // Nothing changed: same map version, same tile version and content, no new tile.
  EXPECT_EQ(stores_.tiles->GetMap("m1")->map_version, 1u);
  EXPECT_EQ(stores_.tiles->GetTileInfo("m1", k)->version, 1u);
  EXPECT_EQ(*stores_.tiles->ReadTileBlob("m1", k, 0, 1), MakeWrite("m1", k, 1).exact_blob);
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", {1, 1}).status(), kNotFound);
}

TEST_P(TileStoreTest, BadBlobsAreRejectedAndNothingIsApplied) {
  const TileKey k{0, 0};
  Commit("job-0", {MakeWrite("m1", {5, 5}, 9)});
  auto expect_rejected = [&](std::vector<TileWrite> tiles, StatusCode code, const std::string& needle) {
    JobCommit c;
    c.map_id = "m1";
    c.job_id = "job-bad";
    c.tiles = std::move(tiles);
    auto r = stores_.tiles->CommitJob(c);
    EXPECT_EQ(r.status().code(), code) << r.status().ToString();
    EXPECT_NE(r.status().message().find(needle), std::string::npos) << r.status().message();
    EXPECT_EQ(stores_.tiles->GetMap("m1")->map_version, 1u);
    EXPECT_FALSE(*stores_.tiles->IsJobApplied("m1", "job-bad"));
  };
  TileWrite garbage = MakeWrite("m1", k, 1);
  garbage.exact_blob = "definitely not a tile";
  expect_rejected({garbage}, StatusCode::kInvalidArgument, "tiles[0].exact_blob: does not decode");

  TileWrite flipped = MakeWrite("m1", k, 1);
  flipped.compact_blob[flipped.compact_blob.size() / 2] ^= 0x40;
  expect_rejected({flipped}, StatusCode::kInvalidArgument, "tiles[0].compact_blob");

  expect_rejected({MakeWrite("other-map", k, 1)}, StatusCode::kInvalidArgument, "encoded for map 'other-map'");

  TileWrite wrong_key = MakeWrite("m1", {1, 0}, 1);
  wrong_key.key = k;
  expect_rejected({wrong_key}, StatusCode::kInvalidArgument, "encodes tile (1, 0), not (0, 0)");

  TileWrite swapped = MakeWrite("m1", k, 1);
  std::swap(swapped.exact_blob, swapped.compact_blob);
  expect_rejected({swapped}, StatusCode::kInvalidArgument, "profile");

  core::TileConfig other;
  other.ndt_resolutions = {4.0, 2.0};
  expect_rejected({MakeWrite("m1", k, 1, other)}, StatusCode::kInvalidArgument, "resolution");

  expect_rejected({MakeWrite("m1", k, 1), MakeWrite("m1", k, 2)}, StatusCode::kInvalidArgument, "appears twice");

  TileWrite del_with_blob = DeleteWrite(k);
  del_with_blob.exact_blob = MakeWrite("m1", k, 1).exact_blob;
  expect_rejected({del_with_blob}, StatusCode::kInvalidArgument, "a deletion carries no blobs");

  TileWrite missing = MakeWrite("m1", k, 1);
  missing.compact_blob.clear();
  expect_rejected({missing}, StatusCode::kInvalidArgument, "empty");

  // A valid tile together with a deletion of a tile that never existed: all or nothing.
  expect_rejected({MakeWrite("m1", k, 1), DeleteWrite({7, 7})}, StatusCode::kFailedPrecondition,
                  "no live version to delete");
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", k).status(), kNotFound);

  JobCommit unknown_map;
  unknown_map.map_id = "nope";
  unknown_map.job_id = "job-1";
  HDMAP_EXPECT_CODE(stores_.tiles->CommitJob(unknown_map).status(), kNotFound);
  JobCommit bad_job;
  bad_job.map_id = "m1";
  bad_job.job_id = "job 1";
  HDMAP_EXPECT_CODE(stores_.tiles->CommitJob(bad_job).status(), kInvalidArgument);
}

TEST_P(TileStoreTest, DeletionMarkersAreVersions) {
  const TileKey a{0, 0}, b{1, 0};
  Commit("job-1", {MakeWrite("m1", a, 1), MakeWrite("m1", b, 2)});
  Commit("job-2", {DeleteWrite(a)});
  auto info = stores_.tiles->GetTileInfo("m1", a);
  ASSERT_TRUE(info.ok());
  EXPECT_TRUE(info->deleted);
  EXPECT_EQ(info->version, 2u);
  EXPECT_EQ(info->job_id, "job-2");
  EXPECT_EQ(info->exact_bytes, 0u);
  HDMAP_EXPECT_CODE(stores_.tiles->ReadTileBlob("m1", a, 0, 2).status(), kNotFound);
  EXPECT_TRUE(stores_.tiles->ReadTileBlob("m1", a, 1, 2).ok());  // the old version stays readable

  TileQuery q;
  q.map_id = "m1";
  auto live = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(live.ok());
  ASSERT_EQ(live->size(), 1u);
  EXPECT_EQ((*live)[0].key, b);
  q.include_deleted = true;
  auto with_deleted = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(with_deleted.ok());
  ASSERT_EQ(with_deleted->size(), 2u);
  EXPECT_TRUE((*with_deleted)[0].deleted);

  // Deleting again fails; re-creating after a deletion continues the version sequence.
  JobCommit again;
  again.map_id = "m1";
  again.job_id = "job-3";
  again.tiles = {DeleteWrite(a)};
  HDMAP_EXPECT_CODE(stores_.tiles->CommitJob(again).status(), kFailedPrecondition);
  Commit("job-4", {MakeWrite("m1", a, 3)});
  EXPECT_EQ(stores_.tiles->GetTileInfo("m1", a)->version, 3u);
  EXPECT_FALSE(stores_.tiles->GetTileInfo("m1", a)->deleted);
}

TEST_P(TileStoreTest, AStaleBaseVersionIsAbortedAndChangesNothing) {
  const TileKey a{0, 0}, b{1, 0};
  Commit("job-1", {MakeWrite("m1", a, 1)});
  // Computed from version 1 of a, and from "no tile" for b: both current, accepted.
  TileWrite wa = MakeWrite("m1", a, 2), wb = MakeWrite("m1", b, 2);
  wa.base_version = 1;
  wb.base_version = 0;
  Commit("job-2", {wa, wb});
  // A job that also started from version 1 of a comes second: ABORTED, nothing written.
  JobCommit stale;
  stale.map_id = "m1";
  stale.job_id = "job-3";
  TileWrite wc = MakeWrite("m1", a, 3), wd = MakeWrite("m1", TileKey{2, 0}, 3);
  wc.base_version = 1;
  wd.base_version = 0;
  stale.tiles = {wd, wc};
  const Status s = stores_.tiles->CommitJob(stale).status();
  HDMAP_EXPECT_CODE(s, kAborted);
  EXPECT_NE(s.message().find("tile (0, 0)"), std::string::npos) << s.ToString();
  EXPECT_EQ(stores_.tiles->GetMap("m1")->map_version, 2u);
  EXPECT_FALSE(*stores_.tiles->IsJobApplied("m1", "job-3"));
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", TileKey{2, 0}).status(), kNotFound);
  // Recomputed from version 2: accepted. A deleted tile counts as "no tile" (base 0).
  wc.base_version = 2;
  stale.tiles = {wd, wc};
  HDMAP_ASSERT_OK(stores_.tiles->CommitJob(stale).status());
  TileWrite del = DeleteWrite(b);
  del.base_version = 1;
  Commit("job-4", {del});
  TileWrite again = MakeWrite("m1", b, 4);
  again.base_version = 0;
  Commit("job-5", {again});
  EXPECT_EQ(stores_.tiles->GetTileInfo("m1", b)->version, 3u);
}

TEST_P(TileStoreTest, JobTilesListsWhatACommitWrote) {
  const TileKey a{0, 0}, b{1, 0}, c{2, 0};
  Commit("job-1", {MakeWrite("m1", a, 1), MakeWrite("m1", b, 1)});
  Commit("job-2", {MakeWrite("m1", c, 2), DeleteWrite(a)});
  auto t = stores_.tiles->JobTiles("m1", "job-2");
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  ASSERT_EQ(t->size(), 2u);
  EXPECT_EQ((*t)[0].key, a);
  EXPECT_TRUE((*t)[0].deleted);
  EXPECT_EQ((*t)[0].version, 2u);
  EXPECT_EQ((*t)[1].key, c);
  EXPECT_EQ((*t)[1].version, 1u);
  EXPECT_EQ((*t)[1].job_id, "job-2");
  auto one = stores_.tiles->JobTiles("m1", "job-1");
  ASSERT_TRUE(one.ok());
  EXPECT_EQ(one->size(), 2u);
  HDMAP_EXPECT_CODE(stores_.tiles->JobTiles("m1", "never").status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.tiles->JobTiles("nomap", "job-1").status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.tiles->JobTiles("m1", "bad id!").status(), kInvalidArgument);
}

TEST_P(TileStoreTest, ListTilesByBoxAndAsOfAMapVersion) {
  // Tile (ix, iy) spans [64 ix, 64 ix + 64) x [64 iy, 64 iy + 64).
  const std::vector<TileKey> keys = {{0, 0}, {1, 0}, {0, 1}, {5, 5}, {-1, -1}, {-2, 0}};
  std::vector<TileWrite> tiles;
  for (size_t i = 0; i < keys.size(); ++i) tiles.push_back(MakeWrite("m1", keys[i], static_cast<unsigned>(i)));
  Commit("job-1", tiles);                                               // map version 1
  Commit("job-2", {MakeWrite("m1", {0, 0}, 50), DeleteWrite({1, 0})});  // map version 2
  Commit("job-3", {MakeWrite("m1", {9, 9}, 51)});                       // map version 3

  auto keys_of = [](const std::vector<TileVersionInfo>& v) {
    std::vector<TileKey> out;
    for (const auto& t : v) out.push_back(t.key);
    return out;
  };
  TileQuery q;
  q.map_id = "m1";
  q.bbox = {{0.0, 0.0, -100.0}, {70.0, 10.0, 100.0}};
  auto r = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{0, 0}}));  // (1, 0) is deleted at the latest version
  q.at_map_version = 1;
  r = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{0, 0}, {1, 0}}));
  EXPECT_EQ((*r)[0].version, 1u);  // as of map version 1, tile (0, 0) was at its version 1
  EXPECT_EQ((*r)[0].job_id, "job-1");

  q.at_map_version.reset();
  q.bbox = {{-70.0, -70.0, 0.0}, {-1.0, -1.0, 0.0}};
  r = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{-1, -1}}));
  q.bbox = {{-70.0, -70.0, 0.0}, {-1.0, 10.0, 0.0}};
  r = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{-2, 0}, {-1, -1}}));  // x = -70 lies in tile ix = -2

  q.bbox.reset();
  r = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{-2, 0}, {-1, -1}, {0, 0}, {0, 1}, {5, 5}, {9, 9}}));
  {  // keyset paging: after a key, at most `limit`, over negative keys and across ix
    TileQuery page = q;
    page.limit = 2;
    page.after_key = TileKey{-1, -1};
    r = stores_.tiles->ListTiles(page);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{0, 0}, {0, 1}}));
    page.after_key = TileKey{0, 1};
    page.limit = 0;
    r = stores_.tiles->ListTiles(page);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{5, 5}, {9, 9}}));
    page.at_map_version = 1;  // pinned: (9, 9) came later, (1, 0) was live then
    page.after_key = TileKey{0, 0};
    r = stores_.tiles->ListTiles(page);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(keys_of(*r), (std::vector<TileKey>{{0, 1}, {1, 0}, {5, 5}}));
  }
  q.at_map_version = 0;
  r = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->empty());

  q.at_map_version = 4;
  HDMAP_EXPECT_CODE(stores_.tiles->ListTiles(q).status(), kOutOfRange);
  q.at_map_version.reset();
  q.bbox = {{10.0, 0.0, 0.0}, {0.0, 10.0, 0.0}};
  HDMAP_EXPECT_CODE(stores_.tiles->ListTiles(q).status(), kInvalidArgument);
  q.bbox = {{std::nan(""), 0.0, 0.0}, {0.0, 10.0, 0.0}};
  HDMAP_EXPECT_CODE(stores_.tiles->ListTiles(q).status(), kInvalidArgument);
  q.bbox = {{-1e300, -1e300, 0.0}, {1e300, 1e300, 0.0}};  // huge but finite: every tile
  r = stores_.tiles->ListTiles(q);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->size(), 6u);
  q.map_id = "nope";
  HDMAP_EXPECT_CODE(stores_.tiles->ListTiles(q).status(), kNotFound);
}

TEST_P(TileStoreTest, ChangedSinceReturnsTheLatestPerTileIncludingDeletions) {
  Commit("job-1", {MakeWrite("m1", {0, 0}, 1), MakeWrite("m1", {1, 0}, 2), MakeWrite("m1", {2, 0}, 3)});
  Commit("job-2", {MakeWrite("m1", {0, 0}, 4)});
  Commit("job-3", {MakeWrite("m1", {0, 0}, 5), DeleteWrite({1, 0})});

  auto all = stores_.tiles->ChangedSince("m1", 0);
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  ASSERT_EQ(all->size(), 3u);
  EXPECT_EQ((*all)[0].key, (TileKey{0, 0}));
  EXPECT_EQ((*all)[0].version, 3u);
  EXPECT_TRUE((*all)[1].deleted);

  auto since1 = stores_.tiles->ChangedSince("m1", 1);
  ASSERT_TRUE(since1.ok());
  ASSERT_EQ(since1->size(), 2u);
  EXPECT_EQ((*since1)[0].key, (TileKey{0, 0}));
  EXPECT_EQ((*since1)[0].map_version, 3u);
  EXPECT_EQ((*since1)[1].key, (TileKey{1, 0}));
  EXPECT_TRUE((*since1)[1].deleted);
  EXPECT_EQ((*since1)[1].job_id, "job-3");

  auto since3 = stores_.tiles->ChangedSince("m1", 3);
  ASSERT_TRUE(since3.ok());
  EXPECT_TRUE(since3->empty());
  HDMAP_EXPECT_CODE(stores_.tiles->ChangedSince("m1", 4).status(), kOutOfRange);
  HDMAP_EXPECT_CODE(stores_.tiles->ChangedSince("nope", 0).status(), kNotFound);
}

TEST_P(TileStoreTest, ACorruptOrMissingBlobIsDataLoss) {
  if (!BlobFiles()) GTEST_SKIP() << "blob files only; damaged objects in S3: s3_blob_test";
  const TileKey k{0, 0};
  const TileWrite w = MakeWrite("m1", k, 1);
  Commit("job-1", {w});
  {
    std::fstream f(BlobFile(w.exact_blob), std::ios::in | std::ios::out | std::ios::binary);
    ASSERT_TRUE(f.good());
    f.seekp(static_cast<std::streamoff>(w.exact_blob.size() / 2));
    f.put(static_cast<char>(w.exact_blob[w.exact_blob.size() / 2] ^ 0x01));
  }
  auto r = stores_.tiles->ReadTileBlob("m1", k, 1, 1);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss) << r.status().ToString();
  EXPECT_NE(r.status().message().find("corrupt"), std::string::npos);
  fs::resize_file(BlobFile(w.compact_blob), 10);
  HDMAP_EXPECT_CODE(stores_.tiles->ReadTileBlob("m1", k, 1, 2).status(), kDataLoss);
  fs::remove(BlobFile(w.compact_blob));
  HDMAP_EXPECT_CODE(stores_.tiles->ReadTileBlob("m1", k, 1, 2).status(), kDataLoss);

  // Committing the same content again heals the damaged copies (content addressing rewrites a
  // file that does not match).
  Commit("job-2", {w});
  EXPECT_EQ(*stores_.tiles->ReadTileBlob("m1", k, 1, 1), w.exact_blob);
  EXPECT_EQ(*stores_.tiles->ReadTileBlob("m1", k, 1, 2), w.compact_blob);
}

// Readers running beside a writer only ever see complete versions whose blobs decode.
TEST_P(TileStoreTest, ConcurrentReadersNeverSeeAHalfWrittenTile) {
  constexpr int kCommits = 12;
  std::vector<std::vector<TileWrite>> jobs;
  for (int j = 0; j < kCommits; ++j) {
    jobs.push_back({MakeWrite("m1", {j % 3, 0}, 100 + j), MakeWrite("m1", {j % 3, 1}, 200 + j)});
  }
  std::atomic<bool> done{false};
  std::atomic<int> reads{0}, failures{0};
  auto reader = [&] {
    while (!done.load()) {
      TileQuery q;
      q.map_id = "m1";
      auto list = stores_.tiles->ListTiles(q);
      if (!list.ok()) {
        ++failures;
        continue;
      }
      for (const TileVersionInfo& t : *list) {
        auto blob = stores_.tiles->ReadTileBlob("m1", t.key, t.version, 2);
        if (!blob.ok() || codec::ContentHash(*blob) != t.compact_hash || !codec::DecodeTile(*blob).ok()) ++failures;
        ++reads;
      }
    }
  };
  std::thread r1(reader), r2(reader);
  uint64_t last = 0;
  for (int j = 0; j < kCommits; ++j) {
    JobCommit c;
    c.map_id = "m1";
    c.job_id = "job-" + std::to_string(j);
    c.tiles = jobs[j];
    auto v = stores_.tiles->CommitJob(c);
    ASSERT_TRUE(v.ok()) << v.status().ToString();
    EXPECT_EQ(*v, last + 1);
    last = *v;
  }
  done = true;
  r1.join();
  r2.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_GT(reads.load(), 0);
}

// Writers in several threads: map versions stay contiguous and per-tile versions never skip.
TEST_P(TileStoreTest, ConcurrentCommitsGetDistinctContiguousVersions) {
  constexpr int kThreads = 3, kPerThread = 4;
  std::vector<std::vector<TileWrite>> writes(kThreads * kPerThread);
  for (int i = 0; i < kThreads * kPerThread; ++i) writes[i] = {MakeWrite("m1", {0, 0}, 300 + i)};
  std::vector<uint64_t> versions(kThreads * kPerThread, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      for (int i = 0; i < kPerThread; ++i) {
        const int n = t * kPerThread + i;
        JobCommit c;
        c.map_id = "m1";
        c.job_id = "job-" + std::to_string(n);
        c.tiles = writes[n];
        auto v = stores_.tiles->CommitJob(c);
        versions[n] = v.ok() ? *v : 0;
      }
    });
  }
  for (auto& t : threads) t.join();
  std::set<uint64_t> distinct(versions.begin(), versions.end());
  EXPECT_EQ(distinct.size(), versions.size());
  EXPECT_EQ(*distinct.begin(), 1u);
  EXPECT_EQ(*distinct.rbegin(), static_cast<uint64_t>(kThreads * kPerThread));
  // The tile's version v was written by the commit that got map version v.
  for (int n = 0; n < kThreads * kPerThread; ++n) {
    auto info = stores_.tiles->GetTileInfo("m1", {0, 0}, versions[n]);
    ASSERT_TRUE(info.ok());
    EXPECT_EQ(info->map_version, versions[n]);
    EXPECT_EQ(info->job_id, "job-" + std::to_string(n));
  }
}

// Two store instances (two processes' worth of connections) race jobs that each start from the
// same snapshot of one tile (base_version): exactly one commit per base wins, the others are
// ABORTED and change nothing, so no job's contribution is ever overwritten unseen.
TEST_P(TileStoreTest, RacingJobsOnOneTileFromTwoInstancesNeverLoseAnUpdate) {
  auto second = OpenEmbeddedStore(StoreConfig(dir_.path()));
  ASSERT_TRUE(second.ok()) << second.status().ToString();
  ASSERT_EQ(Commit("base", {MakeWrite("m1", {0, 0}, 1)}), 1u);
  constexpr int kRounds = 5, kRacers = 4;
  int won_total = 0;
  for (int round = 0; round < kRounds; ++round) {
    auto latest = stores_.tiles->GetTileInfo("m1", {0, 0});
    ASSERT_TRUE(latest.ok());
    std::vector<Status> results(kRacers);
    std::vector<std::thread> threads;
    for (int r = 0; r < kRacers; ++r) {
      threads.emplace_back([&, r] {
        JobCommit c;
        c.map_id = "m1";
        c.job_id = testing::Num("race-", round * kRacers + r);
        TileWrite w = MakeWrite("m1", {0, 0}, 100 + round * kRacers + r);
        w.base_version = latest->version;
        c.tiles = {w};
        TileStore& store = r % 2 == 0 ? *stores_.tiles : *second->tiles;
        results[r] = store.CommitJob(c).status();
      });
    }
    for (auto& t : threads) t.join();
    int won = 0;
    for (const Status& st : results) {
      if (st.ok()) {
        ++won;
      } else {
        EXPECT_EQ(st.code(), StatusCode::kAborted) << st.ToString();
      }
    }
    EXPECT_EQ(won, 1) << "round " << round;
    won_total += won;
  }
  auto map = second->tiles->GetMap("m1");
  ASSERT_TRUE(map.ok());
  EXPECT_EQ(map->map_version, static_cast<uint64_t>(1 + won_total));
  auto tile = second->tiles->GetTileInfo("m1", {0, 0});
  ASSERT_TRUE(tile.ok());
  EXPECT_EQ(tile->version, static_cast<uint64_t>(1 + won_total));
}

// Writers that keep retrying on ABORTED (read the latest version, commit on it) from two
// instances: every commit lands once, no update is lost, and the only error a writer ever sees is
// ABORTED (never a constraint error from two commits taking the same map version).
TEST_P(TileStoreTest, ContendedCompareAndSwapWritersFromTwoInstancesAllLand) {
  auto second = OpenEmbeddedStore(StoreConfig(dir_.path()));
  ASSERT_TRUE(second.ok()) << second.status().ToString();
  ASSERT_EQ(Commit("base", {MakeWrite("m1", {0, 0}, 1)}), 1u);
  constexpr int kWriters = 4, kEach = 8;
  std::vector<std::string> errors(kWriters);
  std::vector<std::thread> threads;
  for (int w = 0; w < kWriters; ++w) {
    threads.emplace_back([&, w] {
      TileStore& store = w % 2 == 0 ? *stores_.tiles : *second->tiles;
      const TileWrite content = MakeWrite("m1", {0, 0}, 50 + w);
      for (int i = 0; i < kEach && errors[w].empty(); ++i) {
        while (true) {
          auto latest = store.GetTileInfo("m1", {0, 0});
          if (!latest.ok()) {
            errors[w] = latest.status().ToString();
            break;
          }
          JobCommit c;
          c.map_id = "m1";
          c.job_id = testing::Num("cas-", w * 100 + i);
          c.tiles = {content};
          c.tiles[0].base_version = latest->version;
          auto r = store.CommitJob(c);
          if (r.ok()) break;
          if (r.status().code() != StatusCode::kAborted) {
            errors[w] = r.status().ToString();
            break;
          }
        }
      }
    });
  }
  for (auto& t : threads) t.join();
  for (const std::string& e : errors) EXPECT_EQ(e, "");
  auto tile = second->tiles->GetTileInfo("m1", {0, 0});
  ASSERT_TRUE(tile.ok());
  EXPECT_EQ(tile->version, static_cast<uint64_t>(1 + kWriters * kEach));
  EXPECT_EQ(second->tiles->GetMap("m1")->map_version, static_cast<uint64_t>(1 + kWriters * kEach));
}

// A commit that failed after writing its blobs (here: ABORTED on a stale base version) leaves
// them unnamed; SweepOrphanBlobs deletes exactly those once they are older than the grace (a
// dry run only counts them), named blobs and young ones stay, and every tile still decodes.
TEST_P(TileStoreTest, OrphanBlobsOfAFailedCommitAreSweptAfterTheGrace) {
  Commit("job-1", {MakeWrite("m1", {0, 0}, 1)});
  TileWrite stale = MakeWrite("m1", {5, 5}, 7);
  stale.base_version = 3;  // the tile has no version: ABORTED after the blobs were written
  JobCommit failed{"m1", "job-x", {stale}, std::nullopt, std::nullopt};
  HDMAP_EXPECT_CODE(stores_.tiles->CommitJob(failed).status(), kAborted);
  auto young = stores_.tiles->SweepOrphanBlobs(3'600'000'000'000, false);
  ASSERT_TRUE(young.ok()) << young.status().ToString();
  EXPECT_EQ(young->examined, 4u);  // job-1's two profiles and job-x's two
  EXPECT_EQ(young->orphans, 0u) << "younger than the grace";
  // S3 times have 1 s resolution (Swift rounds them up).
  std::this_thread::sleep_for(std::chrono::milliseconds(2100));
  auto dry = stores_.tiles->SweepOrphanBlobs(1'000'000'000, true);
  ASSERT_TRUE(dry.ok()) << dry.status().ToString();
  EXPECT_EQ(dry->orphans, 2u);
  EXPECT_EQ(dry->deleted, 0u);
  auto swept = stores_.tiles->SweepOrphanBlobs(1'000'000'000, false);
  ASSERT_TRUE(swept.ok()) << swept.status().ToString();
  EXPECT_EQ(swept->orphans, 2u);
  EXPECT_EQ(swept->deleted, 2u);
  EXPECT_EQ(swept->bytes_deleted, stale.exact_blob.size() + stale.compact_blob.size());
  auto again = stores_.tiles->SweepOrphanBlobs(0, false);
  ASSERT_TRUE(again.ok());
  EXPECT_EQ(again->examined, 2u);
  EXPECT_EQ(again->deleted, 0u) << "named blobs are never swept";
  for (int profile : {1, 2}) {
    auto blob = stores_.tiles->ReadTileBlob("m1", {0, 0}, 1, profile);
    ASSERT_TRUE(blob.ok()) << blob.status().ToString();
    EXPECT_TRUE(codec::DecodeTile(*blob).ok());
  }
  // The failed job, retried right, writes its blobs again.
  failed.tiles[0].base_version = 0;
  ASSERT_TRUE(stores_.tiles->CommitJob(failed).ok());
  EXPECT_EQ(*stores_.tiles->ReadTileBlob("m1", {5, 5}, 1, 1), stale.exact_blob);
  HDMAP_EXPECT_CODE(stores_.tiles->SweepOrphanBlobs(-1, true).status(), kInvalidArgument);
}

// The change feed: a commit or a job change wakes this store's subscribers at once; on
// PostgreSQL also another instance's (another process: LISTEN/NOTIFY); an upload chunk does not.
TEST_P(TileStoreTest, CommitsAndJobChangesWakeTheChangeFeed) {
  ASSERT_TRUE(stores_.changes);
  std::atomic<int> here{0}, there{0};
  const uint64_t sub = stores_.changes->Subscribe([&] { here.fetch_add(1); });
  std::optional<Stores> other;
  uint64_t other_sub = 0;
  if (GetParam() != testing::Backend::kSqlite) {
    // A second instance on the same database, as another hdmapd replica would open it.
    auto o = OpenEmbeddedStore(StoreConfig(dir_.path() + "-other"));
    ASSERT_TRUE(o.ok()) << o.status().ToString();
    other = *o;
    other_sub = other->changes->Subscribe([&] { there.fetch_add(1); });
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // its LISTEN session is up
  }
  auto wait_for = [](std::atomic<int>& n, int at_least) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (n.load() < at_least && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    return n.load() >= at_least;
  };
  Commit("job-1", {MakeWrite("m1", {0, 0}, 1)});
  EXPECT_GE(here.load(), 1) << "this process's subscribers run before CommitJob returns";
  if (other) {
    EXPECT_TRUE(wait_for(there, 1)) << "NOTIFY reached the other instance";
  }
  const int after_commit = here.load();
  auto job = stores_.jobs->Enqueue("m1", "log-1", "veh-1");
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  EXPECT_GT(here.load(), after_commit);
  if (other) {
    const int seen = there.load();
    HDMAP_ASSERT_OK(stores_.jobs->Cancel(job->job_id));
    EXPECT_TRUE(wait_for(there, seen + 1)) << "a job change reached the other instance";
  }
  // An upload chunk is no change to watch.
  const std::string bytes = testing::LogBytes(4096, 3);
  UploadRequest ur;
  ur.log_id = "log-quiet";
  ur.vehicle_id = "veh-1";
  ur.map_id = "m1";
  ur.size_bytes = bytes.size();
  ur.sha256_hex = testing::Sha256Of(bytes);
  auto up = stores_.logs->BeginUpload(ur);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  // On PostgreSQL this store's own LISTEN session also hears the NOTIFYs of the job changes
  // above, asynchronously: let them arrive before counting, then give a chunk's (wrong) wake
  // the same time to show up.
  auto settle = [](std::atomic<int>& n) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    for (int last = -1; n.load() != last && std::chrono::steady_clock::now() < deadline;) {
      last = n.load();
      std::this_thread::sleep_for(std::chrono::milliseconds(300));
    }
  };
  if (other) settle(here);
  const int before_chunk = here.load();
  ASSERT_TRUE(stores_.logs->AppendChunk(up->upload_id, 0, bytes).ok());
  if (other) std::this_thread::sleep_for(std::chrono::milliseconds(300));
  EXPECT_EQ(here.load(), before_chunk);
  stores_.changes->Unsubscribe(sub);
  if (other) other->changes->Unsubscribe(other_sub);
  Commit("job-2", {MakeWrite("m1", {0, 0}, 2)});
  EXPECT_EQ(here.load(), before_chunk) << "unsubscribed";
}

// Several processes starting at once against one fresh database migrate it once.
TEST_P(TileStoreTest, StoresOpeningAtOnceMigrateOnce) {
  ::hdmap::testing::TempDir root;
  EmbeddedStoreConfig fresh = testing::ConfigFor(root.path());
  std::unique_ptr<::hdmap::testing::PgDatabase> db;
  if (GetParam() == testing::Backend::kPostgres) {
    db = std::make_unique<::hdmap::testing::PgDatabase>();
    fresh.database_url = db->url();
  }
  std::vector<Result<Stores>> opened(4, Status::Internal("not run"));
  std::vector<std::thread> threads;
  for (size_t i = 0; i < opened.size(); ++i) {
    threads.emplace_back([&, i] { opened[i] = OpenEmbeddedStore(fresh); });
  }
  for (auto& t : threads) t.join();
  for (const auto& o : opened) ASSERT_TRUE(o.ok()) << o.status().ToString();
  HDMAP_ASSERT_OK(opened[0]->tiles->CreateMap(TestMap("fresh")));
  EXPECT_TRUE(opened[3]->tiles->GetMap("fresh").ok());
  const std::string count_sql = "SELECT COUNT(*) FROM schema_version";
  if (db) {
    EXPECT_EQ(::hdmap::testing::PgDatabase::QueryInt(db->url(), count_sql), kPostgresSchemaVersion);
  } else {
    EXPECT_EQ(testing::SqliteQueryInt(root.path() + "/hdmap.db", count_sql), kEmbeddedSchemaVersion);
  }
}

INSTANTIATE_TEST_SUITE_P(Backends, TileStoreTest, testing::kBlobBackends, testing::BackendName);

}  // namespace
}  // namespace hdmap::storage
