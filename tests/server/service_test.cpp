// The map service end to end: a real server on 127.0.0.1:0 over the real embedded store in a temp
// dir, the real client library, real codec tiles and real drive logs. The vertical slice, one test
// per step (create a map, import a base map, upload with a dropped connection and resume, watch
// the job, sync tiles with a cache, review a report committed through the store), plus
// validation, graceful shutdown with a checkpointed upload, and upload expiry.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <thread>

#include <grpcpp/grpcpp.h>
#include "hdmap/client/local_tile_cache.hpp"
#include "hdmap/digest/sha256.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/v1/map_service.grpc.pb.h"
#include "service_fixtures.hpp"
#include "service_test_fixture.hpp"
#include "testing/tcp_proxy.hpp"

// Last: it pulls in <resolv.h>, whose _res macro breaks Eigen headers included after it.
#include <httplib.h>

namespace {

using hdmap::StatusCode;
using service_test::ServiceTest;
namespace t = hdmap::testing;
namespace v1 = hdmap::v1;
using hdmap::client::MapClient;

TEST_F(ServiceTest, MapsAreCreatedReadAndTheirSettingsUpdated) {
  auto created = admin_->CreateMap(t::MapRequest("city"));
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  EXPECT_EQ(created->map_version(), 0u);
  EXPECT_EQ(admin_->CreateMap(t::MapRequest("city")).status().code(), StatusCode::kAlreadyExists);
  auto info = reader_->GetMapInfo("city");
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_EQ(info->projection().projector_type(), v1::PROJECTOR_LOCAL_CARTESIAN_UTM);
  EXPECT_DOUBLE_EQ(info->projection().origin_latitude_deg(), 35.6812);
  EXPECT_DOUBLE_EQ(info->tile_layout().tile_size_m(), 32.0);
  EXPECT_EQ(info->settings().review_policy(), v1::REVIEW_POLICY_REVIEW);
  v1::MapSettings k2;
  k2.set_confirmations_k(2);
  auto updated = admin_->UpdateMapSettings("city", k2);
  ASSERT_TRUE(updated.ok()) << updated.status().ToString();
  EXPECT_EQ(updated->settings().confirmations_k(), 2u);
  EXPECT_EQ(updated->settings().review_policy(), v1::REVIEW_POLICY_REVIEW) << "unspecified fields keep their value";

  // With an update_mask (AIP-134) exactly the named fields are written, and a named field left at
  // zero is an error, not "unchanged".
  v1::MapSettings auto_merge;
  auto_merge.set_review_policy(v1::REVIEW_POLICY_AUTO_MERGE);
  auto_merge.set_confirmations_k(7);  // not in the mask: ignored
  auto masked = admin_->UpdateMapSettings("city", auto_merge, {"review_policy"});
  ASSERT_TRUE(masked.ok()) << masked.status().ToString();
  EXPECT_EQ(masked->settings().review_policy(), v1::REVIEW_POLICY_AUTO_MERGE);
  EXPECT_EQ(masked->settings().confirmations_k(), 2u);
  auto zero_k = admin_->UpdateMapSettings("city", v1::MapSettings(), {"confirmations_k"});
  EXPECT_EQ(zero_k.status().code(), StatusCode::kInvalidArgument);
  ASSERT_NE(zero_k.status().detail(), nullptr);
  EXPECT_EQ(zero_k.status().detail()->field, "settings.confirmations_k");
  auto unknown = admin_->UpdateMapSettings("city", auto_merge, {"colour"});
  EXPECT_EQ(unknown.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(unknown.status().detail()->field, "update_mask.paths");
  v1::MapSettings both;
  both.set_review_policy(v1::REVIEW_POLICY_REVIEW);
  both.set_confirmations_k(3);
  auto all = admin_->UpdateMapSettings("city", both, {"*"});
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  EXPECT_EQ(all->settings().review_policy(), v1::REVIEW_POLICY_REVIEW);
  EXPECT_EQ(all->settings().confirmations_k(), 3u);
  EXPECT_EQ(engineer_->UpdateMapSettings("city", both, {"*"}).status().code(), StatusCode::kPermissionDenied);
}

TEST_F(ServiceTest, ABaseMapImportIsAppliedOnceAndItsTilesServedByBoxAndLatLon) {
  ASSERT_TRUE(admin_->CreateMap(t::MapRequest("city")).ok());
  // Real codec tiles, built under another map name: re-encoded.
  std::map<hdmap::core::TileKey, hdmap::core::Tile> base;
  const std::vector<std::string> blobs = CityBaseBlobs(&base);
  auto imp = admin_->ImportBaseMap("city", "base-1", false, blobs);
  ASSERT_TRUE(imp.ok()) << imp.status().ToString();
  EXPECT_EQ(imp->tiles_written(), 4u);
  EXPECT_EQ(imp->map_version(), 1u);
  EXPECT_FALSE(imp->already_applied());
  auto again = admin_->ImportBaseMap("city", "base-1", false, blobs);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_TRUE(again->already_applied()) << "the same import id is applied once";

  // Tiles listed by map box and by lat/lon; the compact profile (default) with its hash.
  v1::ListTilesRequest lt;
  lt.set_map_id("city");
  auto all = reader_->ListTiles(lt);
  ASSERT_TRUE(all.ok()) << all.status().ToString();
  ASSERT_EQ(all->tiles_size(), 4);
  EXPECT_EQ(all->map_version(), 1u);
  // A version beyond the map's is OUT_OF_RANGE (canonical gRPC: iterating past the end).
  lt.set_at_map_version(2);
  EXPECT_EQ(reader_->ListTiles(lt).status().code(), StatusCode::kOutOfRange);
  lt.set_at_map_version(0);
  v1::FetchUpdatedTilesRequest beyond;
  beyond.set_map_id("city");
  beyond.set_since_map_version(7);
  EXPECT_EQ(reader_->FetchUpdatedTiles(beyond, [](v1::TileUpdate&) { return hdmap::Status::Ok(); }).status().code(),
            StatusCode::kOutOfRange);
  auto* box = lt.mutable_region()->mutable_map_box();
  box->set_min_x(1);
  box->set_min_y(1);
  box->set_max_x(5);
  box->set_max_y(40);
  auto some = reader_->ListTiles(lt);
  ASSERT_TRUE(some.ok());
  ASSERT_EQ(some->tiles_size(), 2);  // (0,0) and (0,1)
  EXPECT_EQ(some->tiles(0).key().ix(), 0);
  auto* ll = lt.mutable_region()->mutable_lat_lon_box();  // ~10 m around the map origin
  ll->set_min_lat_deg(35.6812);
  ll->set_max_lat_deg(35.68129);
  ll->set_min_lon_deg(139.7671);
  ll->set_max_lon_deg(139.76711);
  auto near_origin = reader_->ListTiles(lt);
  ASSERT_TRUE(near_origin.ok()) << near_origin.status().ToString();
  ASSERT_GE(near_origin->tiles_size(), 1);
  EXPECT_EQ(near_origin->tiles(0).key().ix(), 0);
  EXPECT_EQ(near_origin->tiles(0).key().iy(), 0);

  v1::GetTileRequest gt;
  gt.set_map_id("city");
  gt.mutable_key()->set_ix(1);
  gt.mutable_key()->set_iy(0);
  auto tile = reader_->GetTile(gt);
  ASSERT_TRUE(tile.ok()) << tile.status().ToString();
  EXPECT_EQ(tile->profile(), v1::TILE_PROFILE_COMPACT);
  EXPECT_EQ(tile->content_hash(), hdmap::codec::ContentHash(tile->blob()));
  EXPECT_EQ(tile->content_hash(), tile->info().compact_hash());
  auto decoded = hdmap::codec::DecodeTile(tile->blob());
  ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
  EXPECT_EQ(decoded->header.profile, hdmap::codec::Profile::kCompact);
  EXPECT_EQ(decoded->header.map_id, "city");
  EXPECT_EQ(decoded->tile.key(), (hdmap::core::TileKey{1, 0}));
  gt.set_profile(v1::TILE_PROFILE_EXACT);
  auto exact = reader_->GetTile(gt);
  ASSERT_TRUE(exact.ok());
  auto exact_tile = hdmap::codec::DecodeTile(exact->blob());
  ASSERT_TRUE(exact_tile.ok());
  EXPECT_TRUE(exact_tile->tile.Equals(base.at({1, 0}))) << "the exact profile round-trips bit for bit";
}

TEST_F(ServiceTest, AnUploadCutMidwayResumesIsStoredByteForByteAndQueuedOnce) {
  CreateCityWithBase();
  // Through a proxy that drops the connection mid-upload: the client resumes.
  const std::string log = LogPath("drive-1");
  const uint64_t size = t::WriteDriveLog(log, t::LogHeader("drive-1", "veh-7", "city"), 40, 2000);
  ASSERT_GT(size, 1000000u);
  t::TcpProxy proxy(server_->port());
  proxy.CutAfter(static_cast<int64_t>(size / 2));
  auto via_proxy = hdmap::client::MapClient::Connect("127.0.0.1:" + std::to_string(proxy.port()), [] {
    hdmap::client::ClientConfig c;
    c.token = t::kVehicleToken;
    return c;
  }());
  hdmap::client::UploadOptions uo;
  uo.chunk_bytes = 64 << 10;
  uo.window_bytes = 256 << 10;
  std::vector<hdmap::client::UploadProgress> progress;
  uo.on_progress = [&](const hdmap::client::UploadProgress& p) { progress.push_back(p); };
  auto up = via_proxy->UploadLog(log, uo);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  EXPECT_EQ(proxy.cuts(), 1);
  EXPECT_GE(up->reconnects, 1u);
  EXPECT_FALSE(up->duplicate);
  EXPECT_FALSE(up->job_id.empty());
  EXPECT_EQ(up->bytes, size);
  // Resumed, not restarted: far less than two full uploads went over the wire.
  EXPECT_LT(up->bytes_sent, size + size / 2) << "sent " << up->bytes_sent << " of " << size;
  ASSERT_FALSE(progress.empty());
  EXPECT_EQ(progress.back().acked_bytes, size);
  bool saw_resume = false;
  for (const auto& p : progress) saw_resume = saw_resume || (p.resumed_from > 0 && p.reconnects >= 1);
  EXPECT_TRUE(saw_resume);

  auto upload = vehicle_->GetUpload(up->upload_id);
  ASSERT_TRUE(upload.ok()) << upload.status().ToString();
  EXPECT_EQ(upload->state(), v1::UPLOAD_COMMITTED);
  EXPECT_EQ(upload->job_id(), up->job_id);
  EXPECT_EQ(upload->durable_offset(), size);
  auto committed_path = stores_.logs->LogPath("drive-1");
  ASSERT_TRUE(committed_path.ok()) << committed_path.status().ToString();
  EXPECT_EQ(t::ReadFileBytes(*committed_path), t::ReadFileBytes(log)) << "the stored log is byte-identical";

  // The job waits in the queue; a vehicle sees only its own.
  auto job = vehicle_->GetJob(up->job_id);
  ASSERT_TRUE(job.ok()) << job.status().ToString();
  EXPECT_EQ(job->state(), v1::JOB_QUEUED);
  EXPECT_EQ(job->log_id(), "drive-1");
  EXPECT_EQ(job->map_id(), "city");
  auto other_vehicle = t::ClientAs(server_->port(), t::kVehicle2Token);
  EXPECT_EQ(other_vehicle->GetJob(up->job_id).status().code(), StatusCode::kPermissionDenied);
  auto theirs = other_vehicle->ListJobs({});
  ASSERT_TRUE(theirs.ok());
  EXPECT_TRUE(theirs->empty());
  auto mine = vehicle_->ListJobs({});
  ASSERT_TRUE(mine.ok());
  ASSERT_EQ(mine->size(), 1u);

  // The same log again: recognised, never processed twice.
  auto dup = vehicle_->UploadLog(log);
  ASSERT_TRUE(dup.ok()) << dup.status().ToString();
  EXPECT_TRUE(dup->duplicate);
  EXPECT_EQ(dup->job_id, up->job_id);
  v1::ListJobsRequest by_map;
  by_map.set_map_id("city");
  EXPECT_EQ(engineer_->ListJobs(by_map)->size(), 1u);
}

TEST_F(ServiceTest, WatchJobFollowsTheJobAWorkerRuns) {
  CreateCityWithBase();
  const std::string job_id = UploadedJob();
  ASSERT_FALSE(job_id.empty());
  // A worker, driven here through the JobQueue, runs the job while the engineer watches it.
  std::vector<v1::Job> events;
  hdmap::Status watch_status;
  std::atomic<bool> first_event{false};
  std::thread watcher([&] {
    watch_status = engineer_->WatchJob(job_id, [&](const v1::Job& j) {
      events.push_back(j);
      first_event.store(true);
      return true;
    });
  });
  while (!first_event.load()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  auto leased = stores_.jobs->Lease("worker-1", 60000);
  ASSERT_TRUE(leased.ok() && leased->has_value()) << leased.status().ToString();
  ASSERT_EQ((*leased)->job_id, job_id);
  hdmap::storage::JobProgress prog{"register", 2, 5, 3.0};
  ASSERT_TRUE(stores_.jobs->Heartbeat(job_id, "worker-1", 60000, prog).ok());
  v1::JobResult result;
  result.set_frames_total(5);
  result.set_frames_accepted(4);
  result.set_frames_rejected(1);
  auto* fq = result.add_frames();
  fq->set_index(7);
  fq->set_accepted(false);
  fq->set_reject_reason("nvtl 1.1 below 2.3");
  ASSERT_TRUE(
      stores_.jobs->Finish(job_id, "worker-1", hdmap::storage::JobState::kSucceeded, result.SerializeAsString(), "")
          .ok());
  watcher.join();
  ASSERT_TRUE(watch_status.ok()) << watch_status.ToString();
  ASSERT_GE(events.size(), 2u);
  EXPECT_EQ(events.front().state(), v1::JOB_QUEUED);
  EXPECT_EQ(events.back().state(), v1::JOB_SUCCEEDED);
  EXPECT_EQ(events.back().result().frames_rejected(), 1u);
  auto done = vehicle_->GetJob(job_id);
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->result().frames(0).reject_reason(), "nvtl 1.1 below 2.3");
}

TEST_F(ServiceTest, TileSyncFetchesOnlyTheTilesAJobChanged) {
  const auto base = CreateCityWithBase();
  const std::string job_id = UploadedJob();
  ASSERT_FALSE(job_id.empty());
  // First sync fetches all, the second nothing.
  const std::string cache_dir = dir_.path() + "/cache";
  auto cache = hdmap::client::LocalTileCache::Open(cache_dir, "city");
  ASSERT_TRUE(cache.ok()) << cache.status().ToString();
  auto s1 = hdmap::client::SyncTiles(*reader_, *cache);
  ASSERT_TRUE(s1.ok()) << s1.status().ToString();
  EXPECT_EQ(s1->fetched, 4u);
  EXPECT_EQ(s1->map_version, 1u);
  auto s2 = hdmap::client::SyncTiles(*reader_, *cache);
  ASSERT_TRUE(s2.ok());
  EXPECT_EQ(s2->fetched, 0u);
  EXPECT_EQ(s2->bytes, 0u);

  const uint64_t mv = CommitJobWithTwoRegions(job_id, base);
  ASSERT_GT(mv, 1u);
  auto s3 = hdmap::client::SyncTiles(*reader_, *cache);
  ASSERT_TRUE(s3.ok()) << s3.status().ToString();
  EXPECT_EQ(s3->fetched, 1u) << "only the newer tile";
  EXPECT_EQ(s3->deleted, 1u);
  EXPECT_EQ(s3->cached, 3u);
  EXPECT_EQ(s3->map_version, mv);
  auto reopened = hdmap::client::LocalTileCache::Open(cache_dir, "city");
  ASSERT_TRUE(reopened.ok());
  EXPECT_EQ(reopened->map_version(), mv);
  EXPECT_EQ(reopened->tiles().at({1, 0}).version, 2u);
  EXPECT_EQ(reopened->tiles().count({1, 1}), 0u);
  auto cached_blob = reopened->ReadBlob({1, 0});
  ASSERT_TRUE(cached_blob.ok()) << cached_blob.status().ToString();
  EXPECT_TRUE(hdmap::codec::DecodeTile(*cached_blob).ok());
  // The watermark form: only what changed after map version 1.
  v1::FetchUpdatedTilesRequest fr;
  fr.set_map_id("city");
  fr.set_since_map_version(1);
  int updates = 0, deletions = 0;
  auto wm = reader_->FetchUpdatedTiles(fr, [&](v1::TileUpdate& u) {
    (u.info().deleted() ? deletions : updates)++;
    return hdmap::Status::Ok();
  });
  ASSERT_TRUE(wm.ok()) << wm.status().ToString();
  EXPECT_EQ(*wm, mv);
  EXPECT_EQ(updates, 1);
  EXPECT_EQ(deletions, 1);
}

TEST_F(ServiceTest, ChangeReportsAreFilteredShownAndReviewed) {
  const auto base = CreateCityWithBase();
  const std::string job_id = UploadedJob();
  ASSERT_FALSE(job_id.empty());
  ASSERT_GT(CommitJobWithTwoRegions(job_id, base), 1u);
  v1::ListChangeReportsRequest lc;
  lc.set_map_id("city");
  auto regions = engineer_->ListChangeReports(lc);
  ASSERT_TRUE(regions.ok()) << regions.status().ToString();
  EXPECT_EQ(regions->size(), 2u);
  lc.set_type(v1::CHANGE_ADDED);
  EXPECT_EQ(engineer_->ListChangeReports(lc)->size(), 1u);
  lc.set_type(v1::CHANGE_TYPE_UNSPECIFIED);
  lc.set_min_confidence(0.8);
  EXPECT_EQ(engineer_->ListChangeReports(lc)->at(0).region_id(), "r-added");
  lc.set_min_confidence(0);
  lc.set_state(v1::REGION_CANDIDATE);
  EXPECT_EQ(engineer_->ListChangeReports(lc)->at(0).region_id(), "r-removed");
  lc.set_state(v1::REGION_STATE_UNSPECIFIED);
  auto* rb = lc.mutable_region()->mutable_map_box();
  rb->set_min_x(0);
  rb->set_min_y(30);
  rb->set_max_x(10);
  rb->set_max_y(50);
  auto in_box = engineer_->ListChangeReports(lc);
  ASSERT_EQ(in_box->size(), 1u);
  EXPECT_EQ(in_box->at(0).region_id(), "r-removed");
  lc.clear_region();
  lc.set_since_ns(t::kT0 + 1);
  EXPECT_TRUE(engineer_->ListChangeReports(lc)->empty());
  lc.set_since_ns(0);

  v1::GetChangeReportRequest gr;
  gr.set_map_id("city");
  gr.set_region_id("r-added");
  auto shown = engineer_->GetChangeReport(gr);
  ASSERT_TRUE(shown.ok()) << shown.status().ToString();
  EXPECT_EQ(shown->region().type(), v1::CHANGE_ADDED);
  EXPECT_EQ(shown->region().tiles_size(), 1);
  auto reports = stores_.reports->ListReports("city", 10);
  ASSERT_TRUE(reports.ok() && reports->size() == 1u);
  v1::GetChangeReportRequest grr;
  grr.set_report_id(reports->at(0).report_id);
  auto whole = engineer_->GetChangeReport(grr);
  ASSERT_TRUE(whole.ok()) << whole.status().ToString();
  EXPECT_EQ(whole->report().regions_size(), 2);
  EXPECT_EQ(whole->report().job_id(), job_id);

  v1::ReviewChangeRequest rv;
  rv.set_map_id("city");
  rv.set_region_id("r-added");
  rv.set_decision(v1::REVIEW_ACCEPT);
  rv.set_comment("new kiosk, checked on site");
  auto accepted = engineer_->ReviewChange(rv);
  ASSERT_TRUE(accepted.ok()) << accepted.status().ToString();
  EXPECT_EQ(accepted->region().review(), v1::REVIEW_ACCEPTED);
  EXPECT_EQ(accepted->region().reviewer(), "alice");
  EXPECT_TRUE(accepted->apply_pending()) << "review policy + confirmed + accepted";
  EXPECT_EQ(engineer_->ReviewChange(rv).status().code(), StatusCode::kFailedPrecondition);
  rv.set_region_id("r-removed");
  rv.set_decision(v1::REVIEW_REJECT);
  auto rejected = engineer_->ReviewChange(rv);
  ASSERT_TRUE(rejected.ok());
  EXPECT_EQ(rejected->region().review(), v1::REVIEW_REJECTED);
  EXPECT_FALSE(rejected->apply_pending());
  lc.set_review(v1::REVIEW_ACCEPTED);
  EXPECT_EQ(engineer_->ListChangeReports(lc)->at(0).region_id(), "r-added");
}

// AIP-158 paging on the three List RPCs, page by page over a raw stub: pages by keyset (ties in
// the sort key included), a ListTiles token pins the first page's map version while a job
// commits between pages, tokens are refused with other filters or by another RPC, and the client
// library pages through transparently (`limit` caps).
TEST_F(ServiceTest, ListCallsPageByKeysetAndTokensPinTheirListing) {
  Stop();
  auto tick = std::make_shared<std::atomic<int64_t>>(0);
  clock_ = [tick] { return t::kT0 + (tick->fetch_add(1) / 4) * 1000; };  // ties in created_ns
  Start();
  ASSERT_TRUE(admin_->CreateMap(t::MapRequest("city")).ok());
  std::vector<std::string> blobs;
  for (int ix = 0; ix < 5; ++ix)
    for (int iy = 0; iy < 5; ++iy)
      if (ix + iy != 1) blobs.push_back(t::ExactBlob(t::MakeTile({ix, iy}, 7 + ix * 5 + iy, 300), "city"));
  ASSERT_TRUE(admin_->ImportBaseMap("city", "base-1", false, blobs).ok());
  std::vector<std::string> job_ids;
  for (int i = 0; i < 23; ++i) {
    auto j = stores_.jobs->Enqueue("city", "log-" + std::to_string(i), "veh-7");
    ASSERT_TRUE(j.ok()) << j.status().ToString();
    job_ids.push_back(j->job_id);
  }
  {  // 23 regions, last seen in groups of three (ties broken by id)
    hdmap::storage::JobCommit commit;
    commit.map_id = "city";
    commit.job_id = job_ids[0];
    hdmap::storage::ChangeReport report;
    report.map_id = "city";
    report.job_id = job_ids[0];
    for (int i = 0; i < 23; ++i) {
      hdmap::storage::ChangeRegion r;
      r.region_id = "r-" + std::to_string(100 + i);
      r.map_id = "city";
      r.type = hdmap::storage::ChangeType::kAdded;
      r.bbox_min = {10.0 * i, 1, 0};
      r.bbox_max = {10.0 * i + 2, 3, 2};
      r.confidence = 0.8;
      r.tiles = {{0, 0}};
      r.state = hdmap::storage::RegionState::kConfirmed;
      r.job_ids = {job_ids[0]};
      r.first_seen_ns = r.last_seen_ns = t::kT0 + (i / 3) * 1000;
      report.regions.push_back(r);
    }
    commit.report = report;
    ASSERT_TRUE(stores_.tiles->CommitJob(commit).ok());
  }
  auto channel =
      grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()), grpc::InsecureChannelCredentials());
  auto stub = v1::MapService::NewStub(channel);
  auto call = [&](auto method, const auto& req, auto* resp) {
    grpc::ClientContext ctx;
    ctx.AddMetadata("authorization", "Bearer " + t::kAdminToken);
    return (stub.get()->*method)(&ctx, req, resp);
  };
  using Stub = v1::MapService::Stub;

  // Tiles: pages of 10; a job commits between pages 1 and 2 (changes a tile of page 3 and adds one).
  v1::ListTilesRequest lt;
  lt.set_map_id("city");
  lt.set_page_size(10);
  std::vector<v1::TileInfo> paged;
  std::vector<std::string> tokens;
  uint64_t pinned = 0;
  for (int page = 0;; ++page) {
    v1::ListTilesResponse resp;
    ASSERT_TRUE(call(&Stub::ListTiles, lt, &resp).ok());
    if (page == 0) pinned = resp.map_version();
    EXPECT_EQ(resp.map_version(), pinned) << "page " << page;
    EXPECT_EQ(resp.truncated(), !resp.next_page_token().empty());
    paged.insert(paged.end(), resp.tiles().begin(), resp.tiles().end());
    if (resp.next_page_token().empty()) break;
    EXPECT_EQ(resp.tiles_size(), 10);
    tokens.push_back(resp.next_page_token());
    lt.set_page_token(resp.next_page_token());
    if (page == 0) {
      hdmap::storage::JobCommit commit;
      commit.map_id = "city";
      commit.job_id = job_ids[1];
      commit.tiles.push_back(t::TileWriteOf(t::MakeTile({4, 4}, 1234, 300, job_ids[1]), "city"));
      commit.tiles.push_back(t::TileWriteOf(t::MakeTile({9, 9}, 4321, 300, job_ids[1]), "city"));
      ASSERT_TRUE(stores_.tiles->CommitJob(commit).ok());
    }
  }
  ASSERT_EQ(paged.size(), 23u);
  for (size_t i = 1; i < paged.size(); ++i) {
    const auto& a = paged[i - 1].key();
    const auto& b = paged[i].key();
    EXPECT_TRUE(a.ix() < b.ix() || (a.ix() == b.ix() && a.iy() < b.iy())) << "sorted, no repeats, at " << i;
  }
  EXPECT_EQ(paged.back().key().ix(), 4);
  EXPECT_EQ(paged.back().version(), 1u) << "the pinned version's (4, 4), not the one committed while paging";
  {
    v1::ListTilesRequest fresh;
    fresh.set_map_id("city");
    v1::ListTilesResponse resp;
    ASSERT_TRUE(call(&Stub::ListTiles, fresh, &resp).ok());
    EXPECT_EQ(resp.tiles_size(), 24);
    EXPECT_EQ(resp.map_version(), pinned + 1);
    EXPECT_TRUE(resp.next_page_token().empty());
  }
  {  // a token with other filters, a garbled one, and another RPC's: INVALID_ARGUMENT naming page_token
    v1::ListTilesRequest other = lt;
    other.set_page_token(tokens[0]);
    other.set_include_deleted(true);
    v1::ListTilesResponse resp;
    grpc::Status st = call(&Stub::ListTiles, other, &resp);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("filters differ"), std::string::npos) << st.error_message();
    other = lt;
    other.set_page_token(tokens[0].substr(0, tokens[0].size() - 3) + "zz");
    st = call(&Stub::ListTiles, other, &resp);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("page_token"), std::string::npos) << st.error_message();
    v1::ListJobsRequest lj;
    lj.set_page_token(tokens[0]);
    v1::ListJobsResponse jresp;
    st = call(&Stub::ListJobs, lj, &jresp);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(st.error_message().find("ListTiles"), std::string::npos) << st.error_message();
  }

  // Jobs and regions: pages of 4 over ties in the sort key give the one-page listing exactly.
  {
    v1::ListJobsRequest all;
    all.set_map_id("city");
    all.set_page_size(1000);
    v1::ListJobsResponse one;
    ASSERT_TRUE(call(&Stub::ListJobs, all, &one).ok());
    ASSERT_EQ(one.jobs_size(), 23);
    EXPECT_TRUE(one.next_page_token().empty());
    v1::ListJobsRequest req;
    req.set_map_id("city");
    req.set_page_size(4);
    std::vector<std::string> ids;
    while (true) {
      v1::ListJobsResponse resp;
      ASSERT_TRUE(call(&Stub::ListJobs, req, &resp).ok());
      EXPECT_LE(resp.jobs_size(), 4);
      for (const auto& j : resp.jobs()) ids.push_back(j.job_id());
      if (resp.next_page_token().empty()) break;
      req.set_page_token(resp.next_page_token());
    }
    std::vector<std::string> want;
    for (const auto& j : one.jobs()) want.push_back(j.job_id());
    EXPECT_EQ(ids, want);
  }
  {
    v1::ListChangeReportsRequest all;
    all.set_map_id("city");
    all.set_page_size(1000);
    v1::ListChangeReportsResponse one;
    ASSERT_TRUE(call(&Stub::ListChangeReports, all, &one).ok());
    ASSERT_EQ(one.regions_size(), 23);
    v1::ListChangeReportsRequest req;
    req.set_map_id("city");
    req.set_page_size(4);
    std::vector<std::string> ids;
    while (true) {
      v1::ListChangeReportsResponse resp;
      ASSERT_TRUE(call(&Stub::ListChangeReports, req, &resp).ok());
      for (const auto& r : resp.regions()) ids.push_back(r.region_id());
      if (resp.next_page_token().empty()) break;
      req.set_page_token(resp.next_page_token());
    }
    std::vector<std::string> want;
    for (const auto& r : one.regions()) want.push_back(r.region_id());
    EXPECT_EQ(ids, want);
  }

  {  // ListMaps: sorted by id, paged
    ASSERT_TRUE(admin_->CreateMap(t::MapRequest("z-map")).ok());
    ASSERT_TRUE(admin_->CreateMap(t::MapRequest("a-map")).ok());
    v1::ListMapsRequest lm;
    lm.set_page_size(2);
    v1::ListMapsResponse first, second;
    ASSERT_TRUE(call(&Stub::ListMaps, lm, &first).ok());
    ASSERT_EQ(first.maps_size(), 2);
    EXPECT_EQ(first.maps(0).map_id(), "a-map");
    EXPECT_EQ(first.maps(1).map_id(), "city");
    EXPECT_EQ(first.maps(1).map_version(), pinned + 1);
    lm.set_page_token(first.next_page_token());
    ASSERT_TRUE(call(&Stub::ListMaps, lm, &second).ok());
    ASSERT_EQ(second.maps_size(), 1);
    EXPECT_EQ(second.maps(0).map_id(), "z-map");
    EXPECT_TRUE(second.next_page_token().empty());
    auto maps = reader_->ListMaps();
    ASSERT_TRUE(maps.ok()) << maps.status().ToString();
    EXPECT_EQ(maps->size(), 3u);
  }

  // The client library pages through: everything with limit 0, `limit` items otherwise.
  v1::ListJobsRequest cj;
  cj.set_map_id("city");
  cj.set_page_size(4);
  auto jobs = engineer_->ListJobs(cj);
  ASSERT_TRUE(jobs.ok()) << jobs.status().ToString();
  EXPECT_EQ(jobs->size(), 23u);
  cj.set_limit(9);
  jobs = engineer_->ListJobs(cj);
  ASSERT_TRUE(jobs.ok());
  EXPECT_EQ(jobs->size(), 9u);
  v1::ListChangeReportsRequest cr;
  cr.set_map_id("city");
  cr.set_page_size(5);
  auto regions = engineer_->ListChangeReports(cr);
  ASSERT_TRUE(regions.ok());
  EXPECT_EQ(regions->size(), 23u);
  v1::ListTilesRequest ct;
  ct.set_map_id("city");
  ct.set_page_size(5);
  auto tiles = reader_->ListTiles(ct);
  ASSERT_TRUE(tiles.ok());
  EXPECT_EQ(tiles->tiles_size(), 24);
  EXPECT_FALSE(tiles->truncated());
  ct.set_limit(7);
  tiles = reader_->ListTiles(ct);
  ASSERT_TRUE(tiles.ok());
  EXPECT_EQ(tiles->tiles_size(), 7);
  EXPECT_TRUE(tiles->truncated());
  EXPECT_FALSE(tiles->next_page_token().empty());
}

// GET /metrics during real calls: the counters move by method and code, latency histograms count
// every call, upload bytes and resumes count what was acknowledged, and the store-sampled gauges
// (queue depth, map version) follow the store.
TEST_F(ServiceTest, MetricsEndpointCountsCallsUploadsAndTheQueue) {
  Stop();
  Start([](hdmap::server::ServerConfig& c) { c.metrics.listen = "127.0.0.1:0"; });
  ASSERT_GT(server_->metrics_port(), 0);
  httplib::Client http("127.0.0.1", server_->metrics_port());
  auto scrape = [&] {
    auto r = http.Get("/metrics");
    EXPECT_TRUE(r) << "no answer from /metrics";
    if (!r) return std::string();
    EXPECT_EQ(r->status, 200);
    EXPECT_NE(r->get_header_value("Content-Type").find("text/plain; version=0.0.4"), std::string::npos);
    return r->body;
  };
  // The value of one sample line ("name{labels} value"), or -1 when absent.
  auto value = [](const std::string& page, const std::string& sample) {
    const size_t at = page.find("\n" + sample + " ");
    if (at == std::string::npos) return -1.0;
    return std::stod(page.substr(at + sample.size() + 2));
  };
  const std::string before = scrape();
  EXPECT_NE(before.find("# TYPE hdmap_rpc_duration_seconds histogram"), std::string::npos) << before;
  EXPECT_EQ(value(before, "hdmap_store_up"), 1.0);
  EXPECT_EQ(value(before, R"(hdmap_jobs{state="queued"})"), 0.0);

  CreateMapWithBase();
  EXPECT_EQ(admin_->GetMapInfo("nope").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(admin_->GetMapInfo("nope").status().code(), StatusCode::kNotFound);
  const std::string job = UploadedJob();
  ASSERT_FALSE(job.empty());
  const uint64_t log_bytes = std::filesystem::file_size(LogPath("drive-1"));
  v1::GetTileRequest gt;
  gt.set_map_id("city");
  gt.mutable_key()->set_ix(0);
  gt.mutable_key()->set_iy(0);
  ASSERT_TRUE(reader_->GetTile(gt).ok());
  ASSERT_TRUE(reader_->GetTile(gt).ok());  // the second from the cache

  const std::string after = scrape();
  EXPECT_EQ(value(after, R"(hdmap_rpc_requests_total{method="CreateMap",code="OK"})"), 1.0) << after;
  EXPECT_EQ(value(after, R"(hdmap_rpc_requests_total{method="GetMapInfo",code="NOT_FOUND"})"), 2.0);
  EXPECT_EQ(value(after, R"(hdmap_rpc_requests_total{method="GetTile",code="OK"})"), 2.0);
  EXPECT_EQ(value(after, R"(hdmap_rpc_duration_seconds_count{method="GetMapInfo"})"), 2.0);
  EXPECT_EQ(value(after, R"(hdmap_rpc_duration_seconds_bucket{method="GetMapInfo",le="+Inf"})"), 2.0);
  EXPECT_EQ(value(after, "hdmap_upload_bytes_total"), static_cast<double>(log_bytes));
  EXPECT_EQ(value(after, R"(hdmap_jobs{state="queued"})"), 1.0);
  EXPECT_GE(value(after, "hdmap_jobs_oldest_queued_age_seconds"), 0.0);
  EXPECT_EQ(value(after, R"(hdmap_map_version{map="city"})"), 1.0);
  EXPECT_EQ(value(after, "hdmap_tile_cache_hits_total"), 1.0);
  EXPECT_GE(value(after, "hdmap_tile_cache_misses_total"), 1.0);
  EXPECT_EQ(value(after, "hdmap_upload_resumes_total"), 0.0);

  // A resumed upload counts as one.
  const std::string log2 = LogPath("drive-2");
  t::WriteDriveLog(log2, t::LogHeader("drive-2", "veh-7", "city"), 5, 200);
  hdmap::storage::UploadRequest ur;
  ur.log_id = "drive-2";
  ur.vehicle_id = "veh-7";
  ur.map_id = "city";
  ur.size_bytes = std::filesystem::file_size(log2);
  ur.sha256_hex = hdmap::digest::Sha256Hex(t::ReadFileBytes(log2));
  auto open = stores_.logs->BeginUpload(ur);  // an upload another stream began
  ASSERT_TRUE(open.ok()) << open.status().ToString();
  {  // a stream that resumes it (begin with its upload id), then hangs up
    auto channel =
        grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()), grpc::InsecureChannelCredentials());
    auto stub = v1::MapService::NewStub(channel);
    grpc::ClientContext ctx;
    ctx.AddMetadata("authorization", "Bearer " + t::kVehicleToken);
    auto stream = stub->UploadDriveLog(&ctx);
    v1::UploadDriveLogRequest begin;
    begin.mutable_begin()->set_upload_id(open->upload_id);
    ASSERT_TRUE(stream->Write(begin));
    v1::UploadDriveLogResponse resp;
    ASSERT_TRUE(stream->Read(&resp));
    EXPECT_EQ(resp.upload_id(), open->upload_id);
    stream->WritesDone();
    EXPECT_TRUE(stream->Finish().ok());
  }
  EXPECT_EQ(value(scrape(), "hdmap_upload_resumes_total"), 1.0);
}

TEST_F(ServiceTest, WatchTilesStreamsCommitsInTheRegion) {
  CreateMapWithBase();
  std::vector<v1::TileEvent> events;
  std::atomic<bool> started{false};
  std::thread watcher([&] {
    v1::WatchTilesRequest req;
    req.set_map_id("city");
    auto* b = req.mutable_region()->mutable_map_box();
    b->set_min_x(0);
    b->set_min_y(0);
    b->set_max_x(31);
    b->set_max_y(31);              // tile (0, 0) only
    req.set_since_map_version(1);  // the base map's commit: only later commits are events
    started.store(true);
    auto s = reader_->WatchTiles(req, [&](const v1::TileEvent& e) {
      events.push_back(e);
      return events.size() < 1;
    });
    EXPECT_TRUE(s.ok()) << s.ToString();
  });
  while (!started.load()) std::this_thread::sleep_for(std::chrono::milliseconds(5));
  hdmap::storage::JobCommit c1;
  c1.map_id = "city";
  c1.job_id = "job-outside";
  c1.tiles.push_back(t::TileWriteOf(t::MakeTile({1, 1}, 5), "city"));
  ASSERT_TRUE(stores_.tiles->CommitJob(c1).ok());
  hdmap::storage::JobCommit c2;
  c2.map_id = "city";
  c2.job_id = "job-inside";
  c2.tiles.push_back(t::TileWriteOf(t::MakeTile({0, 0}, 6), "city"));
  auto v2 = stores_.tiles->CommitJob(c2);
  ASSERT_TRUE(v2.ok());
  watcher.join();
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].tile().key().ix(), 0);
  EXPECT_EQ(events[0].tile().job_id(), "job-inside");
  EXPECT_EQ(events[0].map_version(), *v2);
}

// With a poll interval of a minute, WatchTiles and WatchJob still report a commit and a job
// change at once: the store's change feed wakes them.
TEST_F(ServiceTest, WatchersWakeOnAStoreChangeNotAtTheirPollInterval) {
  Stop();
  Start([](hdmap::server::ServerConfig& c) { c.watch.poll_interval_ms = 60000; });
  CreateMapWithBase();
  auto job = stores_.jobs->Enqueue("city", "log-w", "veh-7");
  ASSERT_TRUE(job.ok());
  std::atomic<int> tile_events{0}, job_events{0};
  std::thread tiles([&] {
    v1::WatchTilesRequest req;
    req.set_map_id("city");
    req.set_since_map_version(1);
    auto s = reader_->WatchTiles(req, [&](const v1::TileEvent&) { return tile_events.fetch_add(1) + 1 < 1; });
    EXPECT_TRUE(s.ok()) << s.ToString();
  });
  std::thread jobs([&] {
    auto s = engineer_->WatchJob(job->job_id, [&](const v1::Job& j) {
      job_events.fetch_add(1);
      return j.state() != v1::JOB_CANCELLED;
    });
    EXPECT_TRUE(s.ok()) << s.ToString();
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // both have polled once and wait
  const auto t0 = std::chrono::steady_clock::now();
  hdmap::storage::JobCommit c;
  c.map_id = "city";
  c.job_id = "job-now";
  c.tiles.push_back(t::TileWriteOf(t::MakeTile({0, 0}, 6), "city"));
  ASSERT_TRUE(stores_.tiles->CommitJob(c).ok());
  ASSERT_TRUE(stores_.jobs->Cancel(job->job_id).ok());
  tiles.join();
  jobs.join();
  const double waited_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_EQ(tile_events.load(), 1);
  EXPECT_GE(job_events.load(), 2);  // queued, then cancelled
  EXPECT_LT(waited_s, 10.0) << "woken by the change, not the 60 s poll";
}

TEST_F(ServiceTest, CancelJob) {
  CreateMapWithBase();
  auto job = stores_.jobs->Enqueue("city", "log-x", "veh-7");
  ASSERT_TRUE(job.ok());
  EXPECT_EQ(vehicle_->CancelJob(job->job_id).status().code(), StatusCode::kPermissionDenied);
  auto cancelled = engineer_->CancelJob(job->job_id);
  ASSERT_TRUE(cancelled.ok()) << cancelled.status().ToString();
  EXPECT_EQ(cancelled->state(), v1::JOB_CANCELLED);
  EXPECT_EQ(engineer_->CancelJob("no-such-job").status().code(), StatusCode::kNotFound);
}

// ------------------------------------------------------------------------------ validation

// A raw UploadDriveLog stream, to send what the client library never would.
class RawUpload {
 public:
  RawUpload(int port, const std::string& token) {
    channel_ = grpc::CreateChannel("127.0.0.1:" + std::to_string(port), grpc::InsecureChannelCredentials());
    stub_ = v1::MapService::NewStub(channel_);
    ctx_.AddMetadata("authorization", "Bearer " + token);
    stream_ = stub_->UploadDriveLog(&ctx_);
  }
  // Sends one message; returns the response, or the final status when the stream ended.
  std::pair<std::optional<v1::UploadDriveLogResponse>, grpc::Status> Send(const v1::UploadDriveLogRequest& r) {
    v1::UploadDriveLogResponse resp;
    if (stream_->Write(r) && stream_->Read(&resp)) return {resp, grpc::Status::OK};
    return {std::nullopt, stream_->Finish()};
  }
  grpc::Status Close() {
    stream_->WritesDone();
    v1::UploadDriveLogResponse resp;
    while (stream_->Read(&resp)) {
    }
    return stream_->Finish();
  }

 private:
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::MapService::Stub> stub_;
  grpc::ClientContext ctx_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::UploadDriveLogRequest, v1::UploadDriveLogResponse>> stream_;
};

v1::UploadDriveLogRequest Begin(const hdmap::client::LogFileInfo& f) {
  v1::UploadDriveLogRequest r;
  auto* b = r.mutable_begin();
  b->set_log_id(f.log_id);
  b->set_vehicle_id(f.vehicle_id);
  b->set_map_id(f.map_id);
  b->set_size_bytes(f.size_bytes);
  b->set_sha256_hex(f.sha256_hex);
  return r;
}

v1::UploadDriveLogRequest Chunk(uint64_t offset, std::string data) {
  v1::UploadDriveLogRequest r;
  r.mutable_chunk()->set_offset(offset);
  r.mutable_chunk()->set_data(std::move(data));
  return r;
}

TEST_F(ServiceTest, RequestFieldsAreValidatedNamingTheField) {
  CreateMapWithBase();
  auto expect_invalid = [](const hdmap::Status& s, const std::string& field) {
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << s.ToString();
    EXPECT_NE(s.message().find(field), std::string::npos) << field << " not named in: " << s.message();
  };
  auto bad_id = t::MapRequest("bad/id");
  expect_invalid(admin_->CreateMap(bad_id).status(), "map_id");
  auto bad_lat = t::MapRequest("m2");
  bad_lat.mutable_projection()->set_origin_latitude_deg(95);
  expect_invalid(admin_->CreateMap(bad_lat).status(), "projection");
  auto nan_lon = t::MapRequest("m3");
  nan_lon.mutable_projection()->set_origin_longitude_deg(std::nan(""));
  expect_invalid(admin_->CreateMap(nan_lon).status(), "projection.origin_longitude_deg");
  auto bad_res = t::MapRequest("m4");
  bad_res.mutable_tile_layout()->set_ndt_resolutions_m(0, 3.0);  // does not divide 32 m
  expect_invalid(admin_->CreateMap(bad_res).status(), "tile_layout");
  auto bad_type = t::MapRequest("m5");
  bad_type.mutable_projection()->set_projector_type(v1::PROJECTOR_TYPE_UNSPECIFIED);
  expect_invalid(admin_->CreateMap(bad_type).status(), "projection.projector_type");
  EXPECT_EQ(admin_->GetMapInfo("m2").status().code(), StatusCode::kNotFound) << "nothing was created";

  v1::ListTilesRequest lt;
  lt.set_map_id("city");
  lt.mutable_region()->mutable_lat_lon_box()->set_min_lat_deg(std::nan(""));
  expect_invalid(reader_->ListTiles(lt).status(), "region.lat_lon_box.min_lat_deg");
  auto* ll = lt.mutable_region()->mutable_lat_lon_box();
  ll->set_min_lat_deg(35);
  ll->set_max_lat_deg(36);
  ll->set_min_lon_deg(139);
  ll->set_max_lon_deg(200);
  expect_invalid(reader_->ListTiles(lt).status(), "region.lat_lon_box.max_lon_deg");
  auto* mb = lt.mutable_region()->mutable_map_box();
  mb->set_min_x(10);
  mb->set_max_x(-10);
  expect_invalid(reader_->ListTiles(lt).status(), "region.map_box.min_x");
  mb->set_min_x(-std::numeric_limits<double>::infinity());
  expect_invalid(reader_->ListTiles(lt).status(), "region.map_box.min_x");
  lt.clear_region();
  lt.set_map_id("nowhere");
  auto unknown = reader_->ListTiles(lt);
  EXPECT_EQ(unknown.status().code(), StatusCode::kNotFound);
  EXPECT_NE(unknown.status().message().find("map_id"), std::string::npos);
  v1::GetTileRequest gt;
  gt.set_map_id("city");
  gt.mutable_key()->set_ix(7);
  EXPECT_EQ(reader_->GetTile(gt).status().code(), StatusCode::kNotFound);
  v1::ListChangeReportsRequest lc;
  lc.set_map_id("city");
  lc.set_min_confidence(2);
  expect_invalid(engineer_->ListChangeReports(lc).status(), "min_confidence");
  lc.set_min_confidence(0);
  lc.set_since_ns(5);
  expect_invalid(engineer_->ListChangeReports(lc).status(), "since_ns");
  v1::ReviewChangeRequest rv;
  rv.set_map_id("city");
  rv.set_region_id("r");
  expect_invalid(engineer_->ReviewChange(rv).status(), "decision");

  // An import with a tile of the wrong layout applies nothing.
  std::vector<std::string> blobs = {t::ExactBlob(t::MakeTile({3, 3}, 1), "x"), std::string("garbage")};
  auto imp = admin_->ImportBaseMap("city", "broken", false, blobs);
  EXPECT_FALSE(imp.ok());
  v1::ListTilesRequest all;
  all.set_map_id("city");
  EXPECT_EQ(reader_->ListTiles(all)->tiles_size(), 4) << "nothing of the failed import is visible";
}

// Errors carry google.rpc.Status details that the client library decodes: a reason in hdmap's
// domain, the request field at fault, the missing resource.
TEST_F(ServiceTest, ErrorsCarryAReasonTheFieldAndTheResource) {
  CreateCityWithBase();
  const std::string gm = "atlantis";
  auto missing = reader_->GetMapInfo(gm);
  ASSERT_EQ(missing.status().code(), StatusCode::kNotFound);
  const hdmap::ErrorDetail* d = missing.status().detail();
  ASSERT_NE(d, nullptr) << missing.status().ToString();
  EXPECT_EQ(d->reason, "MAP_NOT_FOUND");
  EXPECT_EQ(d->resource_type, "map");
  EXPECT_EQ(d->resource_name, "atlantis");
  EXPECT_EQ(d->field, "map_id");

  v1::ListChangeReportsRequest lc;
  lc.set_map_id("city");
  lc.mutable_region()->mutable_map_box()->set_min_x(std::nan(""));
  auto bad = engineer_->ListChangeReports(lc);
  ASSERT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  ASSERT_NE(bad.status().detail(), nullptr);
  EXPECT_EQ(bad.status().detail()->field.rfind("region.", 0), 0u) << bad.status().ToString();
  EXPECT_EQ(bad.status().detail()->reason, "INVALID_ARGUMENT");

  auto job = engineer_->GetJob("job-that-never-was");
  ASSERT_EQ(job.status().code(), StatusCode::kNotFound);
  ASSERT_NE(job.status().detail(), nullptr);
  EXPECT_EQ(job.status().detail()->reason, "JOB_NOT_FOUND");
  EXPECT_EQ(job.status().detail()->resource_name, "job-that-never-was");

  auto anon = t::ClientAs(server_->port(), "")->GetMapInfo(gm);
  ASSERT_EQ(anon.status().code(), StatusCode::kUnauthenticated);
  EXPECT_EQ(anon.status().detail()->reason, "TOKEN_MISSING");
  auto denied = vehicle_->GetMapInfo(gm);
  ASSERT_EQ(denied.status().code(), StatusCode::kPermissionDenied);
  EXPECT_EQ(denied.status().detail()->reason, "ROLE_DENIED");
}

TEST_F(ServiceTest, UploadValidationAppliesNothingInvalid) {
  CreateMapWithBase();
  // A log whose frame 5 has a NaN latitude: rejected naming the field; the durable prefix stops
  // before that frame, and no job exists.
  const std::string bad = LogPath("bad");
  t::WriteDriveLog(bad, t::LogHeader("bad-log", "veh-7", "city"), 10, 500, 1, [](v1::DriveLogFrame& f) {
    if (f.index() == 5) f.mutable_gnss()->set_latitude_deg(std::nan(""));
  });
  hdmap::client::UploadOptions small;
  small.chunk_bytes = 4096;
  small.window_bytes = 4096;
  auto r = vehicle_->UploadLog(bad, small);
  ASSERT_EQ(r.status().code(), StatusCode::kInvalidArgument) << r.status().ToString();
  EXPECT_NE(r.status().message().find("gnss.latitude_deg"), std::string::npos) << r.status().message();
  auto info = hdmap::client::InspectLogFile(bad);
  ASSERT_TRUE(info.ok());
  uint64_t frame5_begin = 0, frame5_end = 0;
  {
    auto reader = hdmap::storage::LogReader::Open(bad);
    ASSERT_TRUE(reader.ok());
    ASSERT_TRUE((*reader)->ReadHeader().ok());
    v1::DriveLogFrame f;
    for (int i = 0; i <= 5; ++i) {
      frame5_begin = (*reader)->offset();
      ASSERT_TRUE(*(*reader)->Next(&f));
    }
    frame5_end = (*reader)->offset();
  }
  auto raw_info = stores_.logs->BeginUpload({"bad-log", "veh-7", "city", info->size_bytes, info->sha256_hex});
  ASSERT_TRUE(raw_info.ok()) << raw_info.status().ToString();
  EXPECT_LT(raw_info->durable_offset, frame5_end) << "the invalid frame was never completely stored";
  EXPECT_GE(raw_info->durable_offset + small.chunk_bytes, frame5_begin) << "the valid prefix was kept";
  v1::ListJobsRequest lj;
  lj.set_map_id("city");
  EXPECT_TRUE(engineer_->ListJobs(lj)->empty());

  // Absurd timestamps and frames over the points limit.
  const std::string old = LogPath("old");
  t::WriteDriveLog(old, t::LogHeader("old-log", "veh-7", "city"), 3, 100, 1,
                   [](v1::DriveLogFrame& f) { f.set_timestamp_ns(42); });
  auto o = vehicle_->UploadLog(old);
  EXPECT_EQ(o.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(o.status().message().find("timestamp_ns"), std::string::npos) << o.status().message();

  // A vehicle token may only upload its own logs, even when begin claims otherwise.
  const std::string foreign = LogPath("foreign");
  t::WriteDriveLog(foreign, t::LogHeader("foreign-log", "veh-9", "city"), 3, 100);
  EXPECT_EQ(vehicle_->UploadLog(foreign).status().code(), StatusCode::kPermissionDenied);
  auto finfo = hdmap::client::InspectLogFile(foreign);
  ASSERT_TRUE(finfo.ok());
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    auto begin = Begin(*finfo);
    begin.mutable_begin()->set_vehicle_id("veh-7");  // lies about the vehicle
    auto [resp, st] = raw.Send(begin);
    ASSERT_TRUE(resp.has_value()) << st.error_message();
    const std::string bytes = t::ReadFileBytes(foreign);
    auto [r2, st2] = raw.Send(Chunk(0, bytes.substr(0, 4096)));
    EXPECT_FALSE(r2.has_value());
    EXPECT_EQ(st2.error_code(), grpc::StatusCode::PERMISSION_DENIED) << st2.error_message();
  }

  // Malformed streams.
  const std::string good = LogPath("good");
  t::WriteDriveLog(good, t::LogHeader("good-log", "veh-7", "city"), 4, 100);
  auto ginfo = hdmap::client::InspectLogFile(good);
  ASSERT_TRUE(ginfo.ok());
  const std::string gbytes = t::ReadFileBytes(good);
  auto expect_end = [](const grpc::Status& st, grpc::StatusCode code, const std::string& needle) {
    EXPECT_EQ(st.error_code(), code) << st.error_message();
    EXPECT_NE(st.error_message().find(needle), std::string::npos) << st.error_message();
  };
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    auto b = Begin(*ginfo);
    b.mutable_begin()->set_size_bytes(0);
    expect_end(raw.Send(b).second, grpc::StatusCode::INVALID_ARGUMENT, "begin.size_bytes");
  }
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    auto b = Begin(*ginfo);
    b.mutable_begin()->set_sha256_hex("abc");
    expect_end(raw.Send(b).second, grpc::StatusCode::INVALID_ARGUMENT, "begin.sha256_hex");
  }
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    auto b = Begin(*ginfo);
    b.mutable_begin()->set_map_id("atlantis");
    expect_end(raw.Send(b).second, grpc::StatusCode::NOT_FOUND, "begin.map_id");
  }
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    ASSERT_TRUE(raw.Send(Begin(*ginfo)).first.has_value());
    expect_end(raw.Send(Chunk(0, "")).second, grpc::StatusCode::INVALID_ARGUMENT, "chunk.data");
  }
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    ASSERT_TRUE(raw.Send(Begin(*ginfo)).first.has_value());
    expect_end(raw.Send(Chunk(0, std::string(config_.limits.max_chunk_bytes + 1, 'x'))).second,
               grpc::StatusCode::INVALID_ARGUMENT, "limits.max_chunk_bytes");
  }
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    ASSERT_TRUE(raw.Send(Begin(*ginfo)).first.has_value());
    expect_end(raw.Send(Chunk(100, gbytes.substr(100, 10))).second, grpc::StatusCode::FAILED_PRECONDITION,
               "chunk.offset");
  }
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    ASSERT_TRUE(raw.Send(Begin(*ginfo)).first.has_value());
    auto [ack, st] = raw.Send(Chunk(0, gbytes.substr(0, 1000)));
    ASSERT_TRUE(ack.has_value()) << st.error_message();
    EXPECT_EQ(ack->durable_offset(), 1000u);
    // A retried chunk is idempotent; conflicting bytes are refused.
    auto [ack2, st2] = raw.Send(Chunk(0, gbytes.substr(0, 1000)));
    ASSERT_TRUE(ack2.has_value()) << st2.error_message();
    EXPECT_EQ(ack2->durable_offset(), 1000u);
    v1::UploadDriveLogRequest commit;
    commit.mutable_commit();
    expect_end(raw.Send(commit).second, grpc::StatusCode::FAILED_PRECONDITION, "incomplete");
  }
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    ASSERT_TRUE(raw.Send(Begin(*ginfo)).first.has_value());
    std::string conflicting = gbytes.substr(0, 1000);
    conflicting[500] ^= 1;
    EXPECT_EQ(raw.Send(Chunk(0, conflicting)).second.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  }
  // A whole-log hash that does not match the bytes: DATA_LOSS at commit, no job.
  const std::string other = LogPath("other");
  t::WriteDriveLog(other, t::LogHeader("hash-log", "veh-7", "city"), 3, 100);
  auto oinfo = hdmap::client::InspectLogFile(other);
  ASSERT_TRUE(oinfo.ok());
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    auto b = Begin(*oinfo);
    b.mutable_begin()->set_sha256_hex(std::string(64, 'a'));
    ASSERT_TRUE(raw.Send(b).first.has_value());
    const std::string bytes = t::ReadFileBytes(other);
    ASSERT_TRUE(raw.Send(Chunk(0, bytes)).first.has_value());
    v1::UploadDriveLogRequest commit;
    commit.mutable_commit();
    EXPECT_EQ(raw.Send(commit).second.error_code(), grpc::StatusCode::DATA_LOSS);
  }
  EXPECT_TRUE(engineer_->ListJobs(lj)->empty());
  // The good log still uploads after all that.
  auto ok = vehicle_->UploadLog(good);
  ASSERT_TRUE(ok.ok()) << ok.status().ToString();
  EXPECT_EQ(engineer_->ListJobs(lj)->size(), 1u);
}

TEST_F(ServiceTest, PointsPerFrameLimitIsConfigurable) {
  Stop();
  Start([](hdmap::server::ServerConfig& c) { c.limits.max_points_per_frame = 100; });
  CreateMapWithBase();
  const std::string log = LogPath("dense");
  t::WriteDriveLog(log, t::LogHeader("dense", "veh-7", "city"), 3, 101);
  auto r = vehicle_->UploadLog(log);
  ASSERT_EQ(r.status().code(), StatusCode::kInvalidArgument) << r.status().ToString();
  EXPECT_NE(r.status().message().find("points"), std::string::npos) << r.status().message();
}

TEST_F(ServiceTest, GracefulShutdownCheckpointsAnUploadThatResumesAfterRestart) {
  CreateMapWithBase();
  const std::string log = LogPath("long");
  const uint64_t size = t::WriteDriveLog(log, t::LogHeader("long", "veh-7", "city"), 30, 2000);
  auto info = hdmap::client::InspectLogFile(log);
  ASSERT_TRUE(info.ok());
  const std::string bytes = t::ReadFileBytes(log);
  uint64_t acked = 0;
  std::string upload_id;
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    auto [b, st] = raw.Send(Begin(*info));
    ASSERT_TRUE(b.has_value()) << st.error_message();
    upload_id = b->upload_id();
    for (uint64_t off = 0; off < size / 2; off += 50000) {
      auto [a, s] = raw.Send(Chunk(off, bytes.substr(off, 50000)));
      ASSERT_TRUE(a.has_value()) << s.error_message();
      acked = a->durable_offset();
    }
    // SIGTERM path: the idle stream is ended with UNAVAILABLE and its checkpoint written.
    server_->Shutdown();
    const grpc::Status end = raw.Close();
    EXPECT_EQ(end.error_code(), grpc::StatusCode::UNAVAILABLE) << end.error_message();
  }
  ASSERT_GT(acked, 0u);
  {  // the checkpoint lives in the store, at a chunk boundary within what was acknowledged
    auto ckpt = stores_.logs->LoadUploadCheckpoint(upload_id);
    ASSERT_TRUE(ckpt.ok()) << ckpt.status().ToString();
    EXPECT_GT(ckpt->offset, 0u);
    EXPECT_LE(ckpt->offset, acked);
    EXPECT_FALSE(ckpt->state.empty());
  }
  server_.reset();
  stores_ = {};
  Start();
  auto u = engineer_->GetUpload(upload_id);
  ASSERT_TRUE(u.ok()) << u.status().ToString();
  EXPECT_EQ(u->durable_offset(), acked) << "nothing acknowledged was lost";
  std::vector<hdmap::client::UploadProgress> progress;
  hdmap::client::UploadOptions uo;
  uo.on_progress = [&](const hdmap::client::UploadProgress& p) { progress.push_back(p); };
  auto up = vehicle_->UploadLog(log, uo);
  ASSERT_TRUE(up.ok()) << up.status().ToString();
  EXPECT_EQ(up->upload_id, upload_id);
  ASSERT_FALSE(progress.empty());
  // Resumed at the checkpointed chunk boundary: at most one frame before the durable offset.
  EXPECT_GT(progress.front().resumed_from, 0u);
  EXPECT_LE(progress.front().resumed_from, acked);
  EXPECT_GT(progress.front().resumed_from + 100000, acked);
  EXPECT_LT(up->bytes_sent, size - progress.front().resumed_from + 1);
  auto job = engineer_->GetJob(up->job_id);
  ASSERT_TRUE(job.ok());
  EXPECT_EQ(job->state(), v1::JOB_QUEUED);
}

// hdmapd's maintenance sweeps the blobs a failed commit left (older than
// storage.orphan_blob_grace_s by the store's clock, which runs days ahead here); the map's own
// blobs stay and its tiles are served as before.
TEST_F(ServiceTest, MaintenanceSweepsOrphanBlobsAndKeepsTheMapsOwn) {
  Stop();
  clock_ = [] {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
               .count() +
           1000000000LL * 86400 * 10;
  };
  Start([](hdmap::server::ServerConfig& c) { c.storage.orphan_blob_grace_s = 86400; });
  CreateMapWithBase();
  hdmap::storage::JobCommit failed;
  failed.map_id = "city";
  failed.job_id = "job-failed";
  failed.tiles.push_back(t::TileWriteOf(t::MakeTile({7, 7}, 3), "city"));
  failed.tiles.back().base_version = 5;  // no such version: ABORTED after its blobs were written
  EXPECT_EQ(stores_.tiles->CommitJob(failed).status().code(), StatusCode::kAborted);
  auto before = stores_.tiles->SweepOrphanBlobs(86400LL * 1000000000, true);
  ASSERT_TRUE(before.ok()) << before.status().ToString();
  EXPECT_EQ(before->orphans, 2u);
  server_->RunMaintenance();
  auto after = stores_.tiles->SweepOrphanBlobs(0, true);
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(after->orphans, 0u);
  EXPECT_EQ(after->examined, before->examined - 2);
  v1::FetchUpdatedTilesRequest req;
  req.set_map_id("city");
  size_t fetched = 0;
  auto st = reader_->FetchUpdatedTiles(req, [&](v1::TileUpdate& u) {
    fetched += !u.blob().empty() && hdmap::codec::DecodeTile(u.blob()).ok();
    return hdmap::Status::Ok();
  });
  EXPECT_TRUE(st.ok()) << st.status().ToString();
  EXPECT_EQ(fetched, 4u);
}

TEST_F(ServiceTest, AbandonedUploadsExpire) {
  Stop();
  // The store's clock runs years behind: every upload it records looks abandoned to the sweep.
  clock_ = [] { return hdmap::server::ServerConfig{}.limits.min_timestamp_ns + 1000000000LL * 86400 * 365 * 30; };
  Start([](hdmap::server::ServerConfig& c) { c.uploads.expire_after_s = 3600; });
  CreateMapWithBase();
  const std::string log = LogPath("abandoned");
  t::WriteDriveLog(log, t::LogHeader("abandoned", "veh-7", "city"), 3, 100);
  auto info = hdmap::client::InspectLogFile(log);
  ASSERT_TRUE(info.ok());
  std::string upload_id;
  {
    RawUpload raw(server_->port(), t::kVehicleToken);
    auto [b, st] = raw.Send(Begin(*info));
    ASSERT_TRUE(b.has_value()) << st.error_message();
    upload_id = b->upload_id();
    ASSERT_TRUE(raw.Send(Chunk(0, t::ReadFileBytes(log).substr(0, 500))).first.has_value());
    EXPECT_TRUE(raw.Close().ok());
  }
  server_->RunMaintenance();
  auto u = engineer_->GetUpload(upload_id);
  ASSERT_TRUE(u.ok()) << u.status().ToString();
  EXPECT_EQ(u->state(), v1::UPLOAD_EXPIRED);
  RawUpload raw(server_->port(), t::kVehicleToken);
  v1::UploadDriveLogRequest resume;
  resume.mutable_begin()->set_upload_id(upload_id);
  const auto st = raw.Send(resume).second;
  EXPECT_EQ(st.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << st.error_message();
  EXPECT_NE(st.error_message().find("expired"), std::string::npos);
}

}  // namespace
