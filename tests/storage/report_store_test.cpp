// ReportStore of the embedded store: reports commit with their job, regions keep stable ids,
// reviews, and the ListChangeReports filters.
#include <gtest/gtest.h>

#include <cmath>
#include <optional>

#include "store_test_util.hpp"

namespace hdmap::storage {
namespace {

using testing::MakeWrite;
using testing::TestMap;

ChangeRegion Region(const std::string& id, ChangeType type, core::Vec3 lo, core::Vec3 hi, double confidence,
                    int64_t first_ns, int64_t last_ns) {
  ChangeRegion r;
  r.region_id = id;
  r.type = type;
  r.bbox_min = lo;
  r.bbox_max = hi;
  r.volume_m3 = (hi - lo).prod();
  r.confidence = confidence;
  r.centroid_lat_deg = 35.0001;
  r.centroid_lon_deg = 139.0002;
  r.tiles = {{0, 0}, {1, -1}};
  r.supporting_frames = 12;
  r.supporting_logs = 1;
  r.job_ids = {"job-1"};
  r.first_seen_ns = first_ns;
  r.last_seen_ns = last_ns;
  r.held_evidence = std::string("\x00\x01held", 6);
  return r;
}

class ReportStoreTest : public testing::BackendTest {
 protected:
  void SetUp() override {
    auto s = OpenEmbeddedStore(StoreConfig(dir_.path()));
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    stores_ = *s;
    HDMAP_ASSERT_OK(stores_.tiles->CreateMap(TestMap("m1")));
  }

  Result<uint64_t> Commit(const std::string& job, std::vector<ChangeRegion> regions, std::vector<TileWrite> tiles = {},
                          std::optional<RegionGuard> guard = std::nullopt) {
    JobCommit c;
    c.map_id = "m1";
    c.job_id = job;
    c.region_guard = guard;
    c.tiles = std::move(tiles);
    ChangeReport rep;
    rep.regions = std::move(regions);
    rep.summary_json = R"({"regions": )" + std::to_string(rep.regions.size()) + "}";
    c.report = rep;
    return stores_.tiles->CommitJob(c);
  }

  ::hdmap::testing::TempDir dir_;
  Stores stores_;
};

TEST_P(ReportStoreTest, AReportCommitsWithItsTilesAndRegionsKeepTheirIds) {
  auto v1 = Commit("job-1", {Region("r-a", ChangeType::kAdded, {1, 1, 0}, {3, 2, 2}, 0.6, 100, 200)},
                   {MakeWrite("m1", {0, 0}, 1)});
  ASSERT_TRUE(v1.ok()) << v1.status().ToString();
  auto rep1 = stores_.reports->GetReport("rep:m1:job-1");  // the assigned report id
  ASSERT_TRUE(rep1.ok()) << rep1.status().ToString();
  EXPECT_EQ(rep1->map_id, "m1");
  EXPECT_EQ(rep1->job_id, "job-1");
  EXPECT_EQ(rep1->summary_json, R"({"regions": 1})");
  ASSERT_EQ(rep1->regions.size(), 1u);
  const ChangeRegion& s1 = rep1->regions[0];
  EXPECT_EQ(s1.region_id, "r-a");
  EXPECT_EQ(s1.bbox_max, core::Vec3(3, 2, 2));
  EXPECT_EQ(s1.tiles, (std::vector<core::TileKey>{{0, 0}, {1, -1}}));
  EXPECT_EQ(s1.job_ids, (std::vector<std::string>{"job-1"}));
  EXPECT_DOUBLE_EQ(s1.centroid_lat_deg, 35.0001);
  EXPECT_TRUE(s1.held_evidence.empty());  // snapshots do not keep held evidence

  // A second log sees the same region: same id, updated state; the first report's snapshot stays.
  ChangeRegion again = Region("r-a", ChangeType::kAdded, {1, 1, 0}, {3.5, 2, 2}, 0.9, 100, 300);
  again.supporting_logs = 2;
  again.state = RegionState::kConfirmed;
  again.job_ids = {"job-1", "job-2"};
  ASSERT_TRUE(Commit("job-2", {again}).ok());
  auto latest = stores_.reports->GetRegion("m1", "r-a");
  ASSERT_TRUE(latest.ok()) << latest.status().ToString();
  EXPECT_EQ(latest->supporting_logs, 2u);
  EXPECT_EQ(latest->state, RegionState::kConfirmed);
  EXPECT_EQ(latest->job_ids, (std::vector<std::string>{"job-1", "job-2"}));
  EXPECT_EQ(latest->held_evidence, again.held_evidence);
  EXPECT_EQ(latest->map_id, "m1");
  EXPECT_EQ(stores_.reports->GetReport("rep:m1:job-1")->regions[0].supporting_logs, 1u);

  auto reports = stores_.reports->ListReports("m1", 0);
  ASSERT_TRUE(reports.ok());
  ASSERT_EQ(reports->size(), 2u);
  EXPECT_EQ((*reports)[0].job_id, "job-2");  // newest first
  EXPECT_EQ((*reports)[1].job_id, "job-1");
  HDMAP_EXPECT_CODE(stores_.reports->GetReport("rep:m1:job-9").status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.reports->GetRegion("m1", "r-zz").status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.reports->GetRegion("nope", "r-a").status(), kNotFound);
}

TEST_P(ReportStoreTest, EmptyRegionIdsAreAssignedPerMapVersion) {
  ChangeRegion r = Region("", ChangeType::kRemoved, {0, 0, 0}, {1, 1, 1}, 0.5, 1, 2);
  auto v = Commit("job-1", {r, r});
  ASSERT_TRUE(v.ok()) << v.status().ToString();
  EXPECT_TRUE(stores_.reports->GetRegion("m1", "reg:1:0").ok());
  EXPECT_TRUE(stores_.reports->GetRegion("m1", "reg:1:1").ok());
}

TEST_P(ReportStoreTest, AnInvalidReportRejectsTheWholeCommit) {
  ChangeRegion bad = Region("r-a", ChangeType::kAdded, {0, 0, 0}, {1, 1, 1}, 0.5, 1, 2);
  bad.bbox_max.x() = std::nan("");
  auto r = Commit("job-1", {bad}, {MakeWrite("m1", {0, 0}, 1)});
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << r.status().ToString();
  EXPECT_NE(r.status().message().find("report.regions[0].bbox"), std::string::npos);
  bad = Region("r-a", ChangeType::kAdded, {0, 0, 0}, {1, 1, 1}, 1.5, 1, 2);
  HDMAP_EXPECT_CODE(Commit("job-1", {bad}).status(), kInvalidArgument);
  bad = Region("r a", ChangeType::kAdded, {0, 0, 0}, {1, 1, 1}, 0.5, 1, 2);
  HDMAP_EXPECT_CODE(Commit("job-1", {bad}).status(), kInvalidArgument);
  ChangeRegion dup = Region("r-a", ChangeType::kAdded, {0, 0, 0}, {1, 1, 1}, 0.5, 1, 2);
  HDMAP_EXPECT_CODE(Commit("job-1", {dup, dup}).status(), kInvalidArgument);
  JobCommit wrong_job;
  wrong_job.map_id = "m1";
  wrong_job.job_id = "job-1";
  wrong_job.report = ChangeReport{};
  wrong_job.report->job_id = "job-2";
  HDMAP_EXPECT_CODE(stores_.tiles->CommitJob(wrong_job).status(), kInvalidArgument);
  // Nothing of it landed.
  EXPECT_EQ(stores_.tiles->GetMap("m1")->map_version, 0u);
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", {0, 0}).status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.reports->GetReport("rep:m1:job-1").status(), kNotFound);
  EXPECT_TRUE(stores_.reports->ListReports("m1", 10)->empty());
}

TEST_P(ReportStoreTest, ReviewsAreOnceAndSurviveLaterReports) {
  ASSERT_TRUE(Commit("job-1", {Region("r-a", ChangeType::kChanged, {0, 0, 0}, {1, 1, 1}, 0.7, 1, 2)}).ok());
  HDMAP_EXPECT_CODE(stores_.reports->Review("m1", "r-a", ReviewState::kPending, "", "eng"), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.reports->Review("m1", "r-a", ReviewState::kAccepted, "", ""), kInvalidArgument);
  HDMAP_EXPECT_CODE(stores_.reports->Review("m1", "r-zz", ReviewState::kAccepted, "", "eng"), kNotFound);
  HDMAP_ASSERT_OK(stores_.reports->Review("m1", "r-a", ReviewState::kAccepted, "new kerb, checked", "alice"));
  auto r = stores_.reports->GetRegion("m1", "r-a");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->review, ReviewState::kAccepted);
  EXPECT_EQ(r->review_comment, "new kerb, checked");
  EXPECT_EQ(r->reviewer, "alice");
  auto again = stores_.reports->Review("m1", "r-a", ReviewState::kRejected, "no", "bob");
  EXPECT_EQ(again.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(again.message().find("alice"), std::string::npos);

  // A later job updating the region (claiming it pending) does not undo the review.
  ChangeRegion later = Region("r-a", ChangeType::kChanged, {0, 0, 0}, {1, 1, 1}, 0.8, 1, 5);
  later.review = ReviewState::kRejected;
  later.reviewer = "worker";
  ASSERT_TRUE(Commit("job-2", {later}).ok());
  r = stores_.reports->GetRegion("m1", "r-a");
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->review, ReviewState::kAccepted);
  EXPECT_EQ(r->reviewer, "alice");
  EXPECT_DOUBLE_EQ(r->confidence, 0.8);
  EXPECT_EQ(stores_.reports->GetReport("rep:m1:job-2")->regions[0].review, ReviewState::kAccepted);
}

// Regions carry the map version of the commit that last wrote them; a commit guarded by the
// version it read the regions at is ABORTED by a region written since in its box, or by a later
// write of a region it names, and nothing of it lands. A review does not move the revision.
TEST_P(ReportStoreTest, ARegionGuardAbortsACommitThatReadTheRegionsBeforeAnotherCommitWroteThem) {
  ASSERT_EQ(*Commit("job-1", {Region("r-a", ChangeType::kAdded, {10, 10, 0}, {12, 12, 2}, 0.6, 1, 2)}), 1u);
  EXPECT_EQ(stores_.reports->GetRegion("m1", "r-a")->revision, 1u);
  HDMAP_ASSERT_OK(stores_.reports->Review("m1", "r-a", ReviewState::kAccepted, "", "alice"));
  EXPECT_EQ(stores_.reports->GetRegion("m1", "r-a")->revision, 1u);
  // Read at version 1: r-a is no conflict; a box far from it or one that meets it, both fine.
  ASSERT_EQ(*Commit("job-2", {Region("r-b", ChangeType::kRemoved, {50, 50, 0}, {51, 51, 1}, 0.5, 1, 2)}, {},
                    RegionGuard{1, {0, 0, 0}, {100, 100, 0}}),
            2u);
  // Read at version 1, box meets r-b (written at 2): ABORTED, nothing of the commit lands.
  auto r = Commit("job-3", {Region("r-c", ChangeType::kAdded, {40, 40, 0}, {41, 41, 1}, 0.5, 1, 2)},
                  {MakeWrite("m1", {0, 0}, 3)}, RegionGuard{1, {45, 45, 0}, {60, 60, 0}});
  EXPECT_EQ(r.status().code(), StatusCode::kAborted) << r.status().ToString();
  EXPECT_NE(r.status().message().find("r-b"), std::string::npos) << r.status().message();
  EXPECT_EQ(stores_.tiles->GetMap("m1")->map_version, 2u);
  HDMAP_EXPECT_CODE(stores_.reports->GetRegion("m1", "r-c").status(), kNotFound);
  HDMAP_EXPECT_CODE(stores_.tiles->GetTileInfo("m1", {0, 0}).status(), kNotFound);
  // The same box, not meeting r-b's: fine. Read at 2: fine too.
  ASSERT_EQ(*Commit("job-3", {}, {}, RegionGuard{1, {0, 0, 0}, {49.9, 49.9, 0}}), 3u);
  ASSERT_EQ(*Commit("job-4", {}, {}, RegionGuard{2, {45, 45, 0}, {60, 60, 0}}), 4u);
  // A region the report names, written after the read, aborts even outside the box.
  ChangeRegion moved = Region("r-b", ChangeType::kRemoved, {50, 50, 0}, {52, 52, 1}, 0.7, 1, 3);
  r = Commit("job-5", {moved}, {}, RegionGuard{1, {0, 0, 0}, {1, 1, 0}});
  EXPECT_EQ(r.status().code(), StatusCode::kAborted) << r.status().ToString();
  ASSERT_EQ(*Commit("job-5", {moved}, {}, RegionGuard{4, {0, 0, 0}, {1, 1, 0}}), 5u);
  EXPECT_EQ(stores_.reports->GetRegion("m1", "r-b")->revision, 5u);
  EXPECT_EQ(stores_.reports->GetRegion("m1", "r-a")->revision, 1u);
  // A guard with a bad box is INVALID_ARGUMENT.
  HDMAP_EXPECT_CODE(Commit("job-6", {}, {}, RegionGuard{5, {1, 1, 0}, {0, 0, 0}}).status(), kInvalidArgument);
  HDMAP_EXPECT_CODE(Commit("job-6", {}, {}, RegionGuard{5, {0, 0, 0}, {std::nan(""), 0, 0}}).status(),
                    kInvalidArgument);
}

TEST_P(ReportStoreTest, ListRegionsFilters) {
  std::vector<ChangeRegion> regions = {
      Region("r-1", ChangeType::kAdded, {0, 0, 0}, {2, 2, 2}, 0.9, 100, 150),
      Region("r-2", ChangeType::kRemoved, {50, 50, 0}, {52, 53, 1}, 0.4, 200, 250),
      Region("r-3", ChangeType::kChanged, {-20, -20, 0}, {-18, -19, 3}, 0.7, 300, 350),
      Region("r-4", ChangeType::kAdded, {100, 0, 0}, {101, 1, 1}, 0.2, 400, 450),
  };
  regions[2].state = RegionState::kConfirmed;
  ASSERT_TRUE(Commit("job-1", regions).ok());
  HDMAP_ASSERT_OK(stores_.reports->Review("m1", "r-4", ReviewState::kRejected, "a parked truck", "alice"));

  auto ids = [&](const ReportFilter& f) {
    std::vector<std::string> out;
    auto r = stores_.reports->ListRegions(f);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    if (r.ok()) {
      for (const auto& x : *r) out.push_back(x.region_id);
    }
    return out;
  };
  ReportFilter f;
  f.map_id = "m1";
  EXPECT_EQ(ids(f), (std::vector<std::string>{"r-4", "r-3", "r-2", "r-1"}));  // most recently seen first
  f.limit = 2;
  EXPECT_EQ(ids(f), (std::vector<std::string>{"r-4", "r-3"}));
  {  // keyset paging after (last_seen_ns, region_id): ties in last_seen_ns go by id
    ReportFilter page = f;
    page.after = std::make_pair(int64_t{350}, std::string("r-3"));
    EXPECT_EQ(ids(page), (std::vector<std::string>{"r-2", "r-1"}));
    page.after = std::make_pair(int64_t{250}, std::string("r-1"));  // same time as r-2, id before it
    EXPECT_EQ(ids(page), (std::vector<std::string>{"r-2", "r-1"}));
    page.after = std::make_pair(int64_t{250}, std::string("r-2"));
    EXPECT_EQ(ids(page), (std::vector<std::string>{"r-1"}));
  }
  f.limit = 0;

  ReportFilter box = f;
  box.bbox = {{1.0, 1.0, 0.0}, {51.0, 51.0, 0.0}};  // overlaps r-1 and r-2
  EXPECT_EQ(ids(box), (std::vector<std::string>{"r-2", "r-1"}));
  box.bbox = {{-30.0, -30.0, 0.0}, {-19.5, -19.5, 0.0}};
  EXPECT_EQ(ids(box), (std::vector<std::string>{"r-3"}));

  ReportFilter time = f;
  time.since_ns = 240;
  time.until_ns = 320;  // overlaps r-2 [200, 250] and r-3 [300, 350]
  EXPECT_EQ(ids(time), (std::vector<std::string>{"r-3", "r-2"}));
  time.until_ns.reset();
  time.since_ns = 351;
  EXPECT_EQ(ids(time), (std::vector<std::string>{"r-4"}));

  ReportFilter type = f;
  type.type = ChangeType::kAdded;
  EXPECT_EQ(ids(type), (std::vector<std::string>{"r-4", "r-1"}));
  ReportFilter state = f;
  state.state = RegionState::kConfirmed;
  EXPECT_EQ(ids(state), (std::vector<std::string>{"r-3"}));
  ReportFilter review = f;
  review.review = ReviewState::kRejected;
  EXPECT_EQ(ids(review), (std::vector<std::string>{"r-4"}));
  review.review = ReviewState::kPending;
  EXPECT_EQ(ids(review), (std::vector<std::string>{"r-3", "r-2", "r-1"}));
  ReportFilter conf = f;
  conf.min_confidence = 0.5;
  EXPECT_EQ(ids(conf), (std::vector<std::string>{"r-3", "r-1"}));
  ReportFilter combined = f;
  combined.type = ChangeType::kAdded;
  combined.min_confidence = 0.5;
  combined.review = ReviewState::kPending;
  EXPECT_EQ(ids(combined), (std::vector<std::string>{"r-1"}));

  auto listed = stores_.reports->ListRegions(f);
  ASSERT_TRUE(listed.ok());
  EXPECT_EQ((*listed)[3].held_evidence, regions[0].held_evidence);  // latest state keeps it

  ReportFilter bad = f;
  bad.min_confidence = 2.0;
  HDMAP_EXPECT_CODE(stores_.reports->ListRegions(bad).status(), kInvalidArgument);
  bad = f;
  bad.bbox = {{5.0, 0.0, 0.0}, {1.0, 1.0, 0.0}};
  HDMAP_EXPECT_CODE(stores_.reports->ListRegions(bad).status(), kInvalidArgument);
  bad = f;
  bad.since_ns = 10;
  bad.until_ns = 5;
  HDMAP_EXPECT_CODE(stores_.reports->ListRegions(bad).status(), kInvalidArgument);
  bad = f;
  bad.map_id = "";
  HDMAP_EXPECT_CODE(stores_.reports->ListRegions(bad).status(), kInvalidArgument);
  bad.map_id = "nope";
  HDMAP_EXPECT_CODE(stores_.reports->ListRegions(bad).status(), kNotFound);
}

INSTANTIATE_TEST_SUITE_P(Backends, ReportStoreTest, testing::kBlobBackends, testing::BackendName);

}  // namespace
}  // namespace hdmap::storage
