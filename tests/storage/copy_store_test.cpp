// CopyStore (hdmapd migrate-store): an embedded store with maps, tile versions, a report with a
// reviewed region, jobs in several states, a committed log and an open upload with a checkpoint,
// copied into PostgreSQL + S3 (real servers: the ctest fixture "services"); the copy reads back
// the same through every store interface, the open upload completes there, and a second copy
// into the same destination is refused.
#include <gtest/gtest.h>

#include <fstream>

#include "store_test_util.hpp"

namespace hdmap::storage {
namespace {

using testing::MakeWrite;
using testing::TestMap;

std::string ReadAll(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

ChangeRegion Region(const std::string& id) {
  ChangeRegion r;
  r.region_id = id;
  r.type = ChangeType::kRemoved;
  r.bbox_min = {1.25, 2.5, 0.0};
  r.bbox_max = {3.0, 4.75, 2.0};
  r.volume_m3 = 3.0625;
  r.confidence = 0.8125;
  r.centroid_lat_deg = 35.000123456789;
  r.centroid_lon_deg = 139.000987654321;
  r.tiles = {{0, 0}};
  r.supporting_frames = 12;
  r.supporting_logs = 1;
  r.job_ids = {"job-1"};
  r.first_seen_ns = 1'700'000'000'000'000'001LL;
  r.last_seen_ns = 1'700'000'000'500'000'000LL;
  r.held_evidence = std::string("\x00\x01held\xff", 7);
  return r;
}

TEST(CopyStore, AnEmbeddedStoreMovesIntoPostgresAndS3Whole) {
  ::hdmap::testing::TempDir src_root, dst_root;
  ::hdmap::testing::PgDatabase db;
  const EmbeddedStoreConfig from = testing::ConfigFor(src_root.path());
  EmbeddedStoreConfig to = testing::ConfigFor(dst_root.path());
  to.database_url = db.url();
  to.blobs_s3 = testing::TestBucket();

  // The source: two maps, three commits (one with a report), jobs, a log, an open upload.
  {
    auto s = OpenEmbeddedStore(from);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m1")));
    HDMAP_ASSERT_OK(s->tiles->CreateMap(TestMap("m2")));
    JobCommit c;
    c.map_id = "m1";
    c.job_id = "base";
    c.tiles = {MakeWrite("m1", {0, 0}, 1), MakeWrite("m1", {1, 0}, 2)};
    ASSERT_TRUE(s->tiles->CommitJob(c).ok());
    c.job_id = "job-1";
    c.tiles = {MakeWrite("m1", {0, 0}, 3)};
    ChangeReport rep;
    rep.regions = {Region("reg-a"), Region("reg-b")};
    rep.summary_json = R"({"regions": 2})";
    c.report = rep;
    ASSERT_TRUE(s->tiles->CommitJob(c).ok());
    HDMAP_ASSERT_OK(s->reports->Review("m1", "reg-a", ReviewState::kAccepted, "looks right", "alice"));
    for (int i = 0; i < 3; ++i) ASSERT_TRUE(s->jobs->Enqueue("m1", testing::Num("log-", i), "veh-1").ok());
    auto leased = s->jobs->Lease("w1", 60000);
    ASSERT_TRUE(leased.ok() && leased->has_value());
    HDMAP_ASSERT_OK(s->jobs->Finish((*leased)->job_id, "w1", JobState::kSucceeded, "result-bytes", ""));

    const std::string log = testing::LogBytes(300000, 5);
    UploadRequest r{"log-done", "veh-1", "m1", log.size(), testing::Sha256Of(log)};
    auto up = s->logs->BeginUpload(r);
    ASSERT_TRUE(up.ok());
    ASSERT_TRUE(s->logs->AppendChunk(up->upload_id, 0, log).ok());
    ASSERT_TRUE(s->logs->CommitUpload(up->upload_id).ok());
    const std::string open = testing::LogBytes(200000, 6);
    UploadRequest o{"log-open", "veh-1", "m1", open.size(), testing::Sha256Of(open)};
    auto op = s->logs->BeginUpload(o);
    ASSERT_TRUE(op.ok());
    ASSERT_TRUE(s->logs->AppendChunk(op->upload_id, 0, std::string_view(open).substr(0, 120000)).ok());
    HDMAP_ASSERT_OK(s->logs->SaveUploadCheckpoint(op->upload_id, {100000, "validator-state"}));
  }

  auto stats = CopyStore(from, to);
  ASSERT_TRUE(stats.ok()) << stats.status().ToString();
  EXPECT_EQ(stats->maps, 2u);
  EXPECT_EQ(stats->tile_versions, 3u);
  EXPECT_EQ(stats->blobs, 6u);
  EXPECT_EQ(stats->jobs, 3u);
  EXPECT_EQ(stats->uploads, 2u);
  EXPECT_EQ(stats->logs, 1u);
  EXPECT_EQ(stats->regions, 2u);

  auto a = OpenEmbeddedStore(from);
  auto b = OpenEmbeddedStore(to);
  ASSERT_TRUE(a.ok() && b.ok()) << b.status().ToString();
  EXPECT_EQ(b->metadata, "postgres");
  auto ma = a->tiles->ListMaps();
  auto mb = b->tiles->ListMaps();
  ASSERT_TRUE(ma.ok() && mb.ok());
  ASSERT_EQ(mb->size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_EQ((*mb)[i].map_id, (*ma)[i].map_id);
    EXPECT_EQ((*mb)[i].map_version, (*ma)[i].map_version);
    EXPECT_EQ((*mb)[i].projector_yaml, (*ma)[i].projector_yaml);
    EXPECT_EQ((*mb)[i].created_ns, (*ma)[i].created_ns);
  }
  // Every tile version, its hashes and both blobs (read from the bucket).
  for (uint64_t at : {1u, 2u}) {
    TileQuery q;
    q.map_id = "m1";
    q.at_map_version = at;
    auto ta = a->tiles->ListTiles(q);
    auto tb = b->tiles->ListTiles(q);
    ASSERT_TRUE(ta.ok() && tb.ok());
    ASSERT_EQ(tb->size(), ta->size());
    for (size_t i = 0; i < ta->size(); ++i) {
      EXPECT_EQ((*tb)[i].version, (*ta)[i].version);
      EXPECT_EQ((*tb)[i].compact_hash, (*ta)[i].compact_hash);
      EXPECT_EQ((*tb)[i].job_id, (*ta)[i].job_id);
      for (int profile : {1, 2}) {
        auto ba = a->tiles->ReadTileBlob("m1", (*ta)[i].key, (*ta)[i].version, profile);
        auto bb = b->tiles->ReadTileBlob("m1", (*tb)[i].key, (*tb)[i].version, profile);
        ASSERT_TRUE(ba.ok() && bb.ok()) << bb.status().ToString();
        EXPECT_TRUE(*ba == *bb);
      }
    }
  }
  EXPECT_TRUE(*b->tiles->IsJobApplied("m1", "job-1"));
  // The report and its regions, reviews and held evidence kept.
  auto ra = a->reports->GetRegion("m1", "reg-a");
  auto rb = b->reports->GetRegion("m1", "reg-a");
  ASSERT_TRUE(ra.ok() && rb.ok()) << rb.status().ToString();
  EXPECT_EQ(rb->review, ReviewState::kAccepted);
  EXPECT_EQ(rb->reviewer, "alice");
  EXPECT_EQ(rb->review_comment, "looks right");
  EXPECT_EQ(rb->held_evidence, ra->held_evidence);
  EXPECT_EQ(rb->bbox_min, ra->bbox_min);
  EXPECT_EQ(rb->centroid_lat_deg, ra->centroid_lat_deg);
  EXPECT_EQ(rb->first_seen_ns, ra->first_seen_ns);
  auto reports = b->reports->ListReports("m1", 10);
  ASSERT_TRUE(reports.ok());
  ASSERT_EQ(reports->size(), 1u);
  EXPECT_EQ(reports->front().summary_json, R"({"regions": 2})");
  // Jobs in the same order and states; the queue goes on where it was.
  auto ja = a->jobs->List({});
  auto jb = b->jobs->List({});
  ASSERT_TRUE(ja.ok() && jb.ok());
  ASSERT_EQ(jb->size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ((*jb)[i].job_id, (*ja)[i].job_id);
    EXPECT_EQ((*jb)[i].state, (*ja)[i].state);
    EXPECT_EQ((*jb)[i].result, (*ja)[i].result);
  }
  auto next = b->jobs->Lease("w2", 60000);
  ASSERT_TRUE(next.ok() && next->has_value());
  EXPECT_EQ((*next)->log_id, "log-1");
  // The committed log's bytes, and the open upload resumes and completes in the copy.
  auto path = b->logs->LogPath("log-done");
  ASSERT_TRUE(path.ok()) << path.status().ToString();
  EXPECT_EQ(ReadAll(*path), testing::LogBytes(300000, 5));
  EXPECT_EQ(b->logs->BeginUpload({"log-done", "veh-1", "m1", 300000, testing::Sha256Of(testing::LogBytes(300000, 5))})
                .status()
                .code(),
            StatusCode::kAlreadyExists);
  const std::string open = testing::LogBytes(200000, 6);
  auto resumed = b->logs->BeginUpload({"log-open", "veh-1", "m1", open.size(), testing::Sha256Of(open)});
  ASSERT_TRUE(resumed.ok()) << resumed.status().ToString();
  EXPECT_EQ(resumed->durable_offset, 120000u);
  auto ckpt = b->logs->LoadUploadCheckpoint(resumed->upload_id);
  ASSERT_TRUE(ckpt.ok());
  EXPECT_EQ(ckpt->offset, 100000u);
  EXPECT_EQ(ckpt->state, "validator-state");
  ASSERT_TRUE(b->logs->AppendChunk(resumed->upload_id, 120000, std::string_view(open).substr(120000)).ok());
  auto committed = b->logs->CommitUpload(resumed->upload_id);
  ASSERT_TRUE(committed.ok()) << committed.status().ToString();

  // Not into a store that holds anything.
  EXPECT_EQ(CopyStore(from, to).status().code(), StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace hdmap::storage
