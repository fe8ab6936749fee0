// The worker pipeline end to end on a real embedded store: a base map built from a simulated
// drive with true poses, then a simulated drive of the changed world with moving actors and
// GNSS/INS noise, uploaded into the log store and processed by RunPipeline / Worker.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/import/store_import.hpp"
#include "hdmap/tools/sim/evaluate.hpp"
#include "hdmap/tools/sim/output.hpp"
#include "hdmap/tools/sim/simulator.hpp"
#include "hdmap/workers/map_snapshot.hpp"
#include "hdmap/workers/pipeline.hpp"
#include "hdmap/workers/region_payload.hpp"
#include "hdmap/workers/worker.hpp"

namespace hdmap::workers {
namespace {

namespace fs = std::filesystem;
using core::Pose;
using core::Vec3;

tools::sim::SimConfig SimBase(uint64_t seed) {
  tools::sim::SimConfig c;
  c.seed = seed;
  c.route.length_m = 120;
  c.route.margin_m = 60;
  c.lidar.beams = 32;
  c.threads = 2;
  return c;
}

core::ProjectorInfo ProjectorOf(const tools::sim::SimConfig& c) {
  core::ProjectorInfo info;
  info.projector_type = core::ProjectorType::kLocalCartesian;
  info.map_origin = {c.origin.latitude_deg, c.origin.longitude_deg, c.origin.height_m};
  return info;
}

struct DriveTruth {
  std::map<uint64_t, Pose> T_world_vehicle;
  std::map<uint64_t, Vec3> gnss_error_enu;
  std::vector<tools::sim::ChangeRecord> changes;
  uint64_t frames = 0, dynamic_points = 0;
  tools::sim::ChangeMask mask;
};

std::string Fmt(const Vec3& v) {
  char buf[96];
  std::snprintf(buf, sizeof buf, "(%.2f, %.2f, %.2f)", v.x(), v.y(), v.z());
  return buf;
}

// Simulates a drive into `path`, returning its truth.
DriveTruth Simulate(const tools::sim::SimConfig& cfg, const std::string& path) {
  DriveTruth truth;
  auto summary = tools::sim::SimulateToLog(
      cfg, path,
      [&](const hdmap::v1::DriveLogFrame& f, const tools::sim::FrameTruth& t) {
        truth.T_world_vehicle[f.index()] = t.T_world_vehicle;
        truth.gnss_error_enu[f.index()] = t.gnss_error_enu;
        return Status::Ok();
      },
      &truth.changes);
  EXPECT_TRUE(summary.ok()) << summary.status().ToString();
  if (!summary.ok()) return truth;
  truth.frames = summary->frames;
  truth.dynamic_points = summary->dynamic_points;
  truth.mask = summary->mask;
  return truth;
}

class PipelineTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string(fs::temp_directory_path() / ("hdmap-pipeline-" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    fs::create_directories(*dir_);
    // The base map: a drive of the static world with its true poses, built as `hdmapctl map build`.
    tools::sim::SimConfig base = SimBase(7);
    base.log_true_poses = true;
    Simulate(base, *dir_ + "/base.hdlog");
    tools::MapBuildConfig mb;
    mb.map_id = "sim";
    mb.pose_source = tools::PoseSource::kLog;
    mb.projector = ProjectorOf(base);
    mb.min_range_m = 2.0;
    mb.voxel_m = 0.1;
    auto built = tools::BuildMapFromLog(*dir_ + "/base.hdlog", *dir_ + "/basemap", mb);
    ASSERT_TRUE(built.ok()) << built.status().ToString();
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }

  // A fresh store holding the base map; `k` confirmations.
  storage::Stores OpenStoreWithBaseMap(const std::string& name, uint32_t k,
                                       storage::ReviewPolicy policy = storage::ReviewPolicy::kAutoMerge) {
    storage::EmbeddedStoreConfig sc;
    sc.root = *dir_ + "/" + name;
    sc.fsync = false;  // a test store; durability is tested in tests/storage
    auto stores = storage::OpenEmbeddedStore(sc);
    EXPECT_TRUE(stores.ok()) << stores.status().ToString();
    tools::StoreImportOptions io;
    io.map_id = "sim";
    io.confirmations_k = k;
    io.review_policy = policy;
    auto imported = tools::ImportMapDirIntoStore(*dir_ + "/basemap", *stores, io);
    EXPECT_TRUE(imported.ok()) << imported.status().ToString();
    return *stores;
  }

  // Puts a log file into the log store as a committed upload; returns its log id.
  static std::string Upload(storage::Stores& s, const std::string& path, const std::string& log_id) {
    auto u = tools::PutLogIntoStore(s, path, log_id, "sim-vehicle-1", "sim");
    EXPECT_TRUE(u.ok()) << u.status().ToString();
    return log_id;
  }

  // A worker over `s` as hdmapd runs one (2 pipeline threads).
  static Worker NewWorker(const storage::Stores& s) {
    WorkerConfig wc;
    wc.pipeline.num_threads = 2;
    return Worker(
        s, [](const storage::MapInfo&) { return Projector(); }, wc);
  }

  static core::MapProjector Projector() { return core::MapProjector::Create(ProjectorOf(SimBase(7))).value(); }

  static std::string* dir_;
};
std::string* PipelineTest::dir_ = nullptr;

TEST_F(PipelineTest, RegistersRemovesActorsFindsChangesAndCommitsOnce) {
  storage::Stores s = OpenStoreWithBaseMap("store1", 1);
  tools::sim::SimConfig drive = SimBase(7);
  drive.scenario = {.changed = true, .dynamic = true};
  drive.drive_seed = 11;
  const DriveTruth truth = Simulate(drive, *dir_ + "/changed.hdlog");
  ASSERT_GT(truth.frames, 50u);
  const std::string log_id = Upload(s, *dir_ + "/changed.hdlog", "changed-1");
  PipelineInput in{s, s.tiles->GetMap("sim").value(), Projector(), "job-1", log_id};
  PipelineConfig cfg;
  cfg.num_threads = 2;
  std::vector<std::string> stages;
  auto out = RunPipeline(in, cfg, [&](const storage::JobProgress& p) {
    if (stages.empty() || stages.back() != p.stage) stages.push_back(p.stage);
    return Status::Ok();
  });
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  std::printf("[pipeline] %s\n", out->result.stats.ToJson().c_str());
  EXPECT_EQ(stages, (std::vector<std::string>{"register", "dynamic", "change", "update"}));

  // Registration: most frames accepted, each within 15 cm / 0.3° of the truth (GNSS noise ~1 m).
  const auto& r = out->result;
  EXPECT_EQ(r.stats.frames_total, truth.frames);
  EXPECT_EQ(r.frames.size(), truth.frames);
  EXPECT_GE(r.stats.frames_accepted, r.stats.frames_total * 9 / 10);
  size_t checked = 0;
  for (const auto& q : r.frames) {
    if (!q.accepted) continue;
    ASSERT_TRUE(q.alignment.has_value()) << "frame " << q.index;
    const Pose err = truth.T_world_vehicle.at(q.index).inverse() * q.alignment->transform;
    EXPECT_LT(err.translation().norm(), 0.15) << "frame " << q.index;
    EXPECT_LT(Eigen::AngleAxisd(err.linear()).angle(), 0.3 * M_PI / 180) << "frame " << q.index;
    ++checked;
  }
  EXPECT_GT(checked, 0u);
  // Dynamic removal removed points (the actors), and the commit wrote tiles and a report.
  EXPECT_GT(out->result.stats.points_dynamic, 0u);
  EXPECT_GT(out->result.stats.tiles_updated, 0u);
  EXPECT_GT(out->result.stats.map_version, 1u);
  auto report = s.reports->GetReport(out->result.stats.report_id);
  ASSERT_TRUE(report.ok()) << report.status().ToString();
  // Regions against the truth (docs/benchmarks.md matching rule; K = 1: all confirmed).
  std::vector<tools::sim::DetectedBox> boxes;
  for (const auto& reg : out->regions) {
    boxes.push_back({reg.bbox_min, reg.bbox_max});
    EXPECT_EQ(reg.state, storage::RegionState::kConfirmed);
    EXPECT_EQ(reg.job_ids, std::vector<std::string>{"job-1"});
  }
  const auto m = tools::sim::MatchRegions(tools::sim::TruthFromRecords(truth.changes, truth.mask), boxes);
  std::printf("[pipeline] regions %zu, matched %zu, observable changes %zu, found %zu: precision %.2f recall %.2f\n",
              m.regions, m.matched_regions, m.observable_truths, m.matched_observable_truths, m.precision, m.recall);
  for (size_t i = 0; i < boxes.size(); ++i) {
    const auto& reg = out->regions[i];
    std::printf("[pipeline]   %s region type %d at %s size %s volume %.2f conf %.2f frames %u\n",
                m.region_truth[i] < 0 ? "UNMATCHED" : "matched", static_cast<int>(reg.type),
                Fmt(0.5 * (boxes[i].min + boxes[i].max)).c_str(), Fmt(boxes[i].max - boxes[i].min).c_str(),
                reg.volume_m3, reg.confidence, reg.supporting_frames);
  }
  // Measured here: 7 regions for 7 observable truths (a moved car counts as two), precision 1.00
  // and recall 1.00 (was 0.24 precision with 25 regions before the region rules of
  // docs/change.md). Issue 7's goal is 0.95 for both.
  EXPECT_GE(m.recall, 0.95);
  EXPECT_GE(m.precision, 0.95);
  // Every tile of the new map version decodes.
  storage::TileQuery q;
  q.map_id = "sim";
  const auto listed = s.tiles->ListTiles(q);
  ASSERT_TRUE(listed.ok());
  for (const auto& t : *listed) {
    auto blob = s.tiles->ReadTileBlob("sim", t.key, t.version, 2);
    ASSERT_TRUE(blob.ok());
    EXPECT_TRUE(codec::DecodeTile(*blob).ok());
  }
  // Idempotent: the same job again commits nothing.
  const uint64_t version = s.tiles->GetMap("sim").value().map_version;
  auto again = RunPipeline(in, cfg);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->result.stats.already_applied);
  EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, version);
}

TEST_F(PipelineTest, ReviewPolicyHoldsConfirmedChangesUntilAcceptedThenAWorkerAppliesThem) {
  storage::Stores s = OpenStoreWithBaseMap("store4", 1, storage::ReviewPolicy::kReview);
  tools::sim::SimConfig drive = SimBase(7);
  drive.scenario = {.changed = true, .dynamic = false};
  drive.drive_seed = 12;
  Simulate(drive, *dir_ + "/review.hdlog");
  const std::string log_id = Upload(s, *dir_ + "/review.hdlog", "review-1");
  ASSERT_TRUE(s.jobs->Enqueue("sim", log_id, "sim-vehicle-1").ok());
  Worker w = NewWorker(s);
  auto run = w.RunOnce();
  ASSERT_TRUE(run.ok() && run->leased);
  ASSERT_EQ(run->final_state, storage::JobState::kSucceeded) << run->error;
  storage::ReportFilter rf;
  rf.map_id = "sim";
  auto regions = s.reports->ListRegions(rf);
  ASSERT_TRUE(regions.ok());
  ASSERT_FALSE(regions->empty());
  // Confirmed (K = 1) but waiting for review: the held evidence is not in the map yet.
  const storage::ChangeRegion& r = regions->front();
  EXPECT_EQ(r.state, storage::RegionState::kConfirmed);
  EXPECT_EQ(r.review, storage::ReviewState::kPending);
  const uint64_t before = s.tiles->GetMap("sim").value().map_version;
  // Not accepted yet: applying it is refused and changes nothing.
  PipelineInput in{s, s.tiles->GetMap("sim").value(), Projector(), "apply-early", ""};
  EXPECT_EQ(ApplyReviewedRegion(in, r.region_id, {}).status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, before);
  // Accepted: the apply job (as ReviewChange enqueues it) commits the region's tiles in one commit.
  ASSERT_TRUE(s.reports->Review("sim", r.region_id, storage::ReviewState::kAccepted, "ok", "engineer").ok());
  auto job = s.jobs->Enqueue(storage::JobSpec::ReviewApply("sim", r.region_id));
  ASSERT_TRUE(job.ok());
  auto applied = w.RunOnce();
  ASSERT_TRUE(applied.ok() && applied->leased);
  ASSERT_EQ(applied->final_state, storage::JobState::kSucceeded) << applied->error;
  EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, before + 1);
  storage::TileQuery q;
  q.map_id = "sim";
  const auto tiles = s.tiles->ListTiles(q);
  ASSERT_TRUE(tiles.ok());
  size_t by_apply = 0;
  for (const auto& t : *tiles) by_apply += t.job_id == job->job_id;
  EXPECT_GT(by_apply, 0u);
  // Applying it again (another job id) changes nothing: the region is marked applied.
  in.job_id = "apply-again";
  auto again = ApplyReviewedRegion(in, r.region_id, {});
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_TRUE(again->result.stats.already_applied);
  EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, before + 1);
}

TEST_F(PipelineTest, ChangeSeenInOneOfThreeLogsStaysACandidateAndIsNotApplied) {
  // K = 2: a change seen by one drive (and contradicted by two drives of the unchanged world)
  // stays a candidate across jobs; its evidence stays held aside; region ids are stable.
  storage::Stores s = OpenStoreWithBaseMap("store5", 2);
  Worker w = NewWorker(s);
  auto run_log = [&](const tools::sim::SimConfig& cfg, const std::string& name) {
    Simulate(cfg, *dir_ + "/" + name + ".hdlog");
    const std::string log_id = Upload(s, *dir_ + "/" + name + ".hdlog", name);
    EXPECT_TRUE(s.jobs->Enqueue("sim", log_id, "sim-vehicle-1").ok());
    auto run = w.RunOnce();
    EXPECT_TRUE(run.ok() && run->leased);
    EXPECT_EQ(run->final_state, storage::JobState::kSucceeded) << run->error;
  };
  tools::sim::SimConfig changed = SimBase(7);
  changed.scenario = {.changed = true, .dynamic = false};
  changed.drive_seed = 31;
  run_log(changed, "three-a");
  storage::ReportFilter rf;
  rf.map_id = "sim";
  const auto after_one = s.reports->ListRegions(rf);
  ASSERT_TRUE(after_one.ok());
  ASSERT_FALSE(after_one->empty());
  std::set<std::string> ids;
  for (const auto& r : *after_one) {
    EXPECT_EQ(r.state, storage::RegionState::kCandidate) << r.region_id;
    EXPECT_EQ(r.supporting_logs, 1u);
    ids.insert(r.region_id);
  }
  for (uint64_t d : {32, 33}) {
    tools::sim::SimConfig unchanged = SimBase(7);
    unchanged.drive_seed = d;
    run_log(unchanged, "three-" + std::to_string(d));
  }
  const auto after_three = s.reports->ListRegions(rf);
  ASSERT_TRUE(after_three.ok());
  size_t kept = 0, others = 0, others_confirmed = 0;
  for (const auto& r : *after_three) {
    const Vec3 c = 0.5 * (r.bbox_min + r.bbox_max);
    std::printf("[three] %s %s type %d state %d logs %u at %s\n", r.region_id.c_str(),
                ids.count(r.region_id) ? "first-drive" : "later", static_cast<int>(r.type), static_cast<int>(r.state),
                r.supporting_logs, Fmt(c).c_str());
    if (!ids.count(r.region_id)) {
      // Found by the unchanged-world drives themselves: false detections. Measured: one region,
      // seen by both unchanged drives (so confirmed at K = 2), next to the first drive's
      // building annex (the annex's weakly supported rim reached the map); before evidence in
      // held regions was held aside too, three. A regression guard, not the goal (zero).
      ++others;
      others_confirmed += r.state == storage::RegionState::kConfirmed;
      continue;
    }
    ++kept;
    EXPECT_EQ(r.state, storage::RegionState::kCandidate) << r.region_id;
    EXPECT_EQ(r.supporting_logs, 1u) << r.region_id;
    EXPECT_EQ(r.job_ids.size(), 1u) << r.region_id;
  }
  EXPECT_EQ(kept, ids.size()) << "the first drive's regions keep their ids";
  EXPECT_LE(others, 1u);
  EXPECT_LE(others_confirmed, 1u);
  std::printf(
      "[three] %zu regions of the changed drive stayed candidates; %zu regions came from the unchanged drives\n", kept,
      others);
}

TEST_F(PipelineTest, ABadGnssStartIsFoundByTheBootstrapGridNotChainedFromAWrongMinimum) {
  // Drive seed 33 starts with its GNSS/INS prior 3.9 m behind the truth along the road. From the
  // prior alone NDT can converge to a wrong minimum 4 m off (NVTL ~0.6 against ~1.4), inside
  // the correction gate; predictions from it then carry the error on, and the gate rejects the
  // right pose. The bootstrap grid (RegistrationConfig::bootstrap_*) keeps the best-explained
  // start instead, and rejected runs end the chain.
  storage::Stores s = OpenStoreWithBaseMap("store-boot", 1);
  tools::sim::SimConfig drive = SimBase(7);
  drive.drive_seed = 33;
  drive.max_frames = 60;
  const DriveTruth truth = Simulate(drive, *dir_ + "/boot.hdlog");
  const std::string log_id = Upload(s, *dir_ + "/boot.hdlog", "boot-1");
  auto worst = [&](const PipelineOutput& out, size_t* accepted) {
    double e = 0;
    *accepted = 0;
    for (const auto& q : out.result.frames) {
      if (!q.accepted) continue;
      e = std::max(e, (truth.T_world_vehicle.at(q.index).inverse() * q.alignment->transform).translation().norm());
      ++*accepted;
    }
    return e;
  };
  const Vec3 prior_err = truth.gnss_error_enu.at(0);
  std::printf("[boot] GNSS error at frame 0: %.2f m\n", prior_err.head<2>().norm());
  PipelineConfig cfg;
  cfg.num_threads = 2;
  PipelineInput in{s, s.tiles->GetMap("sim").value(), Projector(), "job-boot", log_id};
  auto out = RunPipeline(in, cfg);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  size_t accepted = 0;
  const double e = worst(*out, &accepted);
  PipelineConfig old = cfg;  // before the bootstrap: the prior only, chains never reset
  old.registration.bootstrap_steps = 0;
  old.registration.reset_after_rejections = 1000;
  old.registration.max_bootstrap_correction_m = old.registration.max_correction_m;
  // On a store of its own: the first job's commit changed the map this one would register against.
  storage::Stores s_old = OpenStoreWithBaseMap("store-boot-old", 1);
  Upload(s_old, *dir_ + "/boot.hdlog", log_id);
  PipelineInput in_old{s_old, s_old.tiles->GetMap("sim").value(), Projector(), "job-boot-old", log_id};
  auto out_old = RunPipeline(in_old, old);
  ASSERT_TRUE(out_old.ok()) << out_old.status().ToString();
  size_t accepted_old = 0;
  const double e_old = worst(*out_old, &accepted_old);
  std::printf(
      "[boot] worst accepted frame error %.3f m over %zu frames (%llu bootstrapped); prior only: %.3f m "
      "over %zu frames\n",
      e, accepted, static_cast<unsigned long long>(out->result.stats.bootstrap_frames), e_old, accepted_old);
  EXPECT_GT(prior_err.head<2>().norm(), 3.0);  // the premise
  EXPECT_GT(e_old, 1.0);                       // and what it did before (measured 4.2 m, 37 frames)
  EXPECT_LT(e, 0.15);
  EXPECT_GE(accepted, 58u);
  EXPECT_GE(out->result.stats.bootstrap_frames, 1u);
  // Bad bootstrap settings are refused.
  for (auto bad :
       {+[](RegistrationConfig* r) { r->bootstrap_steps = 6; }, +[](RegistrationConfig* r) { r->bootstrap_step_m = 0; },
        +[](RegistrationConfig* r) { r->max_bootstrap_correction_m = -1; },
        +[](RegistrationConfig* r) { r->reset_after_rejections = 0; }}) {
    PipelineConfig c;
    bad(&c.registration);
    EXPECT_EQ(c.Validate().code(), StatusCode::kInvalidArgument);
  }
}

TEST_F(PipelineTest, GarbageGnssFailsTheJobAndCommitsNothing) {
  storage::Stores s = OpenStoreWithBaseMap("store2", 1);
  tools::sim::SimConfig drive = SimBase(7);
  drive.max_frames = 30;
  drive.origin.latitude_deg += 0.01;  // GNSS 1.1 km north of the map: no overlap
  Simulate(drive, *dir_ + "/far.hdlog");
  const std::string log_id = Upload(s, *dir_ + "/far.hdlog", "far-1");
  const uint64_t version = s.tiles->GetMap("sim").value().map_version;
  // Through the Worker: the job fails with the reason, the map is unchanged.
  ASSERT_TRUE(s.jobs->Enqueue("sim", log_id, "sim-vehicle-1").ok());
  Worker w = NewWorker(s);
  auto run = w.RunOnce();
  ASSERT_TRUE(run.ok()) << run.status().ToString();
  ASSERT_TRUE(run->leased);
  EXPECT_EQ(run->final_state, storage::JobState::kFailed);
  auto job = s.jobs->Get(run->job_id).value();
  EXPECT_EQ(job.state, storage::JobState::kFailed);
  EXPECT_NE(job.error.find("no_map"), std::string::npos) << job.error;
  EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, version);
  auto none = w.RunOnce();
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->leased);
}

// Same content up to rounding of the moments: keys and counts bit for bit, moments within 1e-9
// (relative), evidence hits/misses and provenance equal.
void ExpectSameTile(const core::Tile& a, const core::Tile& b, const std::string& what) {
  for (size_t l = 0; l < a.num_layers(); ++l) {
    const auto ca = a.SortedCells(l), cb = b.SortedCells(l);
    ASSERT_EQ(ca.size(), cb.size()) << what << " layer " << l;
    for (size_t i = 0; i < ca.size(); ++i) {
      ASSERT_EQ(ca[i].key, cb[i].key) << what;
      ASSERT_EQ(ca[i].stats.count, cb[i].stats.count) << what;
      for (int j = 0; j < 3; ++j) {
        EXPECT_NEAR(ca[i].stats.sum[j], cb[i].stats.sum[j], 1e-9 * std::max(1.0, std::abs(cb[i].stats.sum[j])));
      }
      for (int j = 0; j < 6; ++j) {
        EXPECT_NEAR(ca[i].stats.sum_sq[j], cb[i].stats.sum_sq[j],
                    1e-9 * std::max(1.0, std::abs(cb[i].stats.sum_sq[j])));
      }
    }
  }
  const auto ea = a.SortedEvidence(), eb = b.SortedEvidence();
  size_t na = 0, nb = 0;  // cells whose counts went back to zero may stay listed with 0/0
  for (const auto& e : ea) na += e.cell.hits + e.cell.misses > 0;
  for (const auto& e : eb) nb += e.cell.hits + e.cell.misses > 0;
  EXPECT_EQ(na, nb) << what;
  for (const auto& e : eb) {
    const core::EvidenceCell* c = a.FindEvidence(e.key);
    ASSERT_TRUE(c || e.cell.hits + e.cell.misses == 0) << what;
    if (c) {
      EXPECT_TRUE(c->hits == e.cell.hits && c->misses == e.cell.misses) << what;
    }
  }
  EXPECT_EQ(a.provenance(), b.provenance()) << what;
}

std::map<core::TileKey, core::Tile> TilesAt(storage::Stores& s, std::optional<uint64_t> map_version) {
  storage::TileQuery q;
  q.map_id = "sim";
  q.at_map_version = map_version;
  std::map<core::TileKey, core::Tile> out;
  const auto listed = s.tiles->ListTiles(q);
  EXPECT_TRUE(listed.ok());
  if (!listed.ok()) return out;
  for (const auto& t : *listed) {
    auto d = codec::DecodeTile(s.tiles->ReadTileBlob("sim", t.key, t.version, 1).value());
    EXPECT_TRUE(d.ok());
    if (d.ok()) out.emplace(t.key, std::move(d->tile));
  }
  return out;
}

// Two jobs from the same snapshot: the one that commits second rebuilds its tiles on the first's
// (no lost update). Then the drive is reverted: the map is exactly the base map plus the other
// job's contribution again, in a new version; the tiles the drive created are deleted.
TEST_F(PipelineTest, ConcurrentCommitsKeepBothContributionsAndARevertSubtractsOneJobExactly) {
  storage::Stores s = OpenStoreWithBaseMap("store6", 1);
  tools::sim::SimConfig drive = SimBase(7);
  drive.scenario = {.changed = true, .dynamic = true};
  drive.drive_seed = 11;
  Simulate(drive, *dir_ + "/revert.hdlog");
  const std::string log_id = Upload(s, *dir_ + "/revert.hdlog", "revert-1");
  const uint64_t base_version = s.tiles->GetMap("sim").value().map_version;
  const auto base = TilesAt(s, std::nullopt);
  ASSERT_FALSE(base.empty());
  PipelineInput in{s, s.tiles->GetMap("sim").value(), Projector(), "job-r", log_id};
  PipelineConfig cfg;
  cfg.num_threads = 2;
  // While the drive runs (after its snapshot), another job adds a few points to every map tile.
  bool other_done = false;
  auto out = RunPipeline(in, cfg, [&](const storage::JobProgress& p) {
    if (other_done || p.stage != "change") return Status::Ok();
    other_done = true;
    storage::JobCommit c;
    c.map_id = "sim";
    c.job_id = "other";
    for (const auto& [k, t] : base) {
      core::Tile extra = t;
      const core::Vec3 o = core::TileGrid(in.map.tile_config.tile_size).Origin(k);
      core::Points pts = {o + Vec3(1.1, 2.2, 0.3), o + Vec3(1.3, 2.1, 0.4), o + Vec3(1.2, 2.4, 0.2)};
      extra.InsertPoints(pts, "other");
      storage::TileWrite w;
      w.key = k;
      w.base_version = s.tiles->GetTileInfo("sim", k).value().version;
      codec::EncodeOptions eo;
      eo.map_id = "sim";
      eo.profile = codec::Profile::kExact;
      w.exact_blob = codec::EncodeTile(extra, eo).value();
      eo.profile = codec::Profile::kCompact;
      w.compact_blob = codec::EncodeTile(extra, eo).value();
      c.tiles.push_back(std::move(w));
    }
    return s.tiles->CommitJob(c).status();
  });
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ASSERT_TRUE(other_done);
  EXPECT_EQ(out->result.stats.map_version, base_version + 2);
  EXPECT_GT(out->result.stats.regions_applied, 0u) << "the drive should apply change regions (removed surface too)";
  const auto with_other = TilesAt(s, base_version + 1);
  const auto after = TilesAt(s, std::nullopt);
  size_t written = 0;
  for (const auto& [k, t] : after) {
    if (base.count(k)) {
      EXPECT_EQ(t.provenance().count("other"), 1u) << "lost update in tile " << k.ix << "," << k.iy;
    }
    written += t.provenance().count("job-r");
  }
  EXPECT_GT(written, 0u);

  // A job that was never applied cannot be reverted; nothing changes.
  PipelineInput rin = in;
  rin.job_id = "revert:nope";
  EXPECT_EQ(RevertJob(rin, "nope", cfg).status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, base_version + 2);
  // Revert the drive through the worker, as hdmapd's RevertJob enqueues it.
  auto job = s.jobs->Enqueue(storage::JobSpec::Revert("sim", "job-r"));
  ASSERT_TRUE(job.ok());
  Worker w = NewWorker(s);
  auto run = w.RunOnce();
  ASSERT_TRUE(run.ok() && run->leased);
  ASSERT_EQ(run->final_state, storage::JobState::kSucceeded) << run->error;
  EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, base_version + 3);
  const auto reverted = TilesAt(s, std::nullopt);
  ASSERT_EQ(reverted.size(), with_other.size()) << "tiles the drive created are deleted";
  for (const auto& [k, t] : with_other) {
    auto it = reverted.find(k);
    ASSERT_NE(it, reverted.end());
    ExpectSameTile(it->second, t, "tile " + std::to_string(k.ix) + "," + std::to_string(k.iy));
  }
  // Idempotent: the revert job again commits nothing.
  rin.job_id = job->job_id;
  auto again = RevertJob(rin, "job-r", cfg);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_TRUE(again->result.stats.already_applied);
  // Reverting the revert re-applies the drive: the map is the drive's version again.
  rin.job_id = "revert:" + job->job_id;
  auto redo = RevertJob(rin, job->job_id, cfg);
  ASSERT_TRUE(redo.ok()) << redo.status().ToString();
  const auto redone = TilesAt(s, std::nullopt);
  ASSERT_EQ(redone.size(), after.size());
  for (const auto& [k, t] : after) {
    auto it = redone.find(k);
    ASSERT_NE(it, redone.end());
    ExpectSameTile(it->second, t, "re-applied tile " + std::to_string(k.ix) + "," + std::to_string(k.iy));
  }
}

// Two drives of the changed world over the same tiles and the same change regions (K = 2, review
// policy: their evidence is held in the regions), committed A then B, B then A, and concurrently
// both ways (the second job runs whole while the first waits between reading the ledger and
// committing, through the progress hook): the same tiles and the same regions with the same
// supporting logs and jobs in every case. Without the region guard the concurrent commit
// overwrote the other job's regions (one supporting log, one job each).
TEST_F(PipelineTest, TwoJobsOnOneRegionGiveTheSameLedgerInEitherOrderAndConcurrently) {
  const std::string a_path = *dir_ + "/ledger-a.hdlog", b_path = *dir_ + "/ledger-b.hdlog";
  for (uint64_t seed : {41, 42}) {
    tools::sim::SimConfig drive = SimBase(7);
    drive.scenario = {.changed = true, .dynamic = false};
    drive.drive_seed = seed;
    drive.max_frames = 50;
    Simulate(drive, seed == 41 ? a_path : b_path);
  }
  struct Outcome {
    std::map<core::TileKey, core::Tile> tiles;
    std::vector<storage::ChangeRegion> regions;  // sorted by box
  };
  PipelineConfig cfg;
  cfg.num_threads = 2;
  // order: "ab", "ba" (one after the other), "a|b", "b|a" (the second inside the first).
  auto run = [&](const std::string& order) -> Outcome {
    storage::Stores s = OpenStoreWithBaseMap("ledger-" + std::string(order == "a|b"   ? "ab-c"
                                                                     : order == "b|a" ? "ba-c"
                                                                                      : order),
                                             2, storage::ReviewPolicy::kReview);
    Upload(s, a_path, "log-a");
    Upload(s, b_path, "log-b");
    const storage::MapInfo map = s.tiles->GetMap("sim").value();
    auto input = [&](char which) {
      return PipelineInput{s, map, Projector(), std::string("job-") + which, std::string("log-") + which};
    };
    const char first = order[0], second = order.back();
    if (order.size() == 2) {
      for (char which : {first, second}) {
        auto out = RunPipeline(input(which), cfg);
        EXPECT_TRUE(out.ok()) << order << ": " << out.status().ToString();
      }
    } else {
      bool ran = false;
      auto out = RunPipeline(input(first), cfg, [&](const storage::JobProgress& p) -> Status {
        if (ran || p.stage != "update") return Status::Ok();  // "update": the ledger is read, nothing committed
        ran = true;
        auto inner = RunPipeline(input(second), cfg);
        return inner.ok() ? Status::Ok() : inner.status();
      });
      EXPECT_TRUE(out.ok()) << order << ": " << out.status().ToString();
      EXPECT_TRUE(ran);
      if (out.ok()) {
        EXPECT_EQ(out->result.stats.map_version, map.map_version + 2) << "the first job commits second";
      }
    }
    EXPECT_EQ(s.tiles->GetMap("sim").value().map_version, map.map_version + 2) << order;
    Outcome o;
    o.tiles = TilesAt(s, std::nullopt);
    storage::ReportFilter rf;
    rf.map_id = "sim";
    o.regions = s.reports->ListRegions(rf).value();
    std::sort(o.regions.begin(), o.regions.end(), [](const auto& x, const auto& y) {
      return std::make_tuple(x.bbox_min.x(), x.bbox_min.y(), x.bbox_min.z()) <
             std::make_tuple(y.bbox_min.x(), y.bbox_min.y(), y.bbox_min.z());
    });
    return o;
  };
  auto held_points = [](const storage::ChangeRegion& r) {
    uint64_t n = 0;
    auto pl = DecodeRegionPayload(r.held_evidence);
    EXPECT_TRUE(pl.ok()) << r.region_id;
    if (!pl.ok()) return n;
    for (const auto& [k, blob] : pl->held_tiles) {
      for (const auto& c : codec::DecodeTile(blob).value().tile.SortedCells(0)) n += c.stats.count;
    }
    return n;
  };
  const Outcome ref = run("ab");
  ASSERT_FALSE(ref.regions.empty());
  size_t both = 0;
  for (const auto& r : ref.regions) both += r.supporting_logs == 2;
  EXPECT_GT(both, 0u) << "the drives should share regions";
  auto rel = [](double a, double b) { return std::abs(a - b) / std::max(1.0, std::max(std::abs(a), std::abs(b))); };
  for (const std::string order : {"ba", "a|b", "b|a"}) {
    const Outcome o = run(order);
    // Tiles: the same tiles with both jobs' contributions; per tile the points agree to the few
    // that registration against the other job's points (in the later job's snapshot) moves
    // across a cell or region border.
    ASSERT_EQ(o.tiles.size(), ref.tiles.size()) << order;
    double worst_tile = 0;
    for (const auto& [k, t] : ref.tiles) {
      auto it = o.tiles.find(k);
      ASSERT_NE(it, o.tiles.end()) << order;
      EXPECT_EQ(it->second.provenance().size(), t.provenance().size()) << order << " tile " << k.ix << "," << k.iy;
      for (const auto& [job, n] : t.provenance()) EXPECT_EQ(it->second.provenance().count(job), 1u) << order << job;
      uint64_t na = 0, nb = 0;
      for (const auto& c : t.SortedCells(0)) na += c.stats.count;
      for (const auto& c : it->second.SortedCells(0)) nb += c.stats.count;
      worst_tile = std::max(worst_tile, rel(static_cast<double>(na), static_cast<double>(nb)));
    }
    EXPECT_LT(worst_tile, 0.01) << order;
    // Regions: the same regions (type, state, box, supporting logs and jobs) exactly; each job
    // holds its points in the cells the region has when it commits, so cells and held points
    // depend on the order by a few per cent (a lost update would halve them).
    ASSERT_EQ(o.regions.size(), ref.regions.size()) << order;
    double worst_volume = 0, worst_held = 0;
    for (size_t i = 0; i < ref.regions.size(); ++i) {
      const storage::ChangeRegion &x = ref.regions[i], &y = o.regions[i];
      const std::string what = order + " region at " + Fmt(x.bbox_min);
      EXPECT_EQ(y.type, x.type) << what;
      EXPECT_EQ(y.state, x.state) << what;
      EXPECT_TRUE(y.bbox_min.isApprox(x.bbox_min, 1e-12) && y.bbox_max.isApprox(x.bbox_max, 1e-12)) << what;
      EXPECT_EQ(y.supporting_logs, x.supporting_logs) << what;
      std::set<std::string> xj(x.job_ids.begin(), x.job_ids.end()), yj(y.job_ids.begin(), y.job_ids.end());
      EXPECT_EQ(yj, xj) << what;
      worst_volume = std::max(worst_volume, rel(x.volume_m3, y.volume_m3));
      worst_held = std::max(worst_held, rel(static_cast<double>(held_points(x)), static_cast<double>(held_points(y))));
    }
    EXPECT_LT(worst_volume, 0.05) << order;
    EXPECT_LT(worst_held, 0.3) << order;
    std::printf("[ledger] %s vs ab: %zu tiles, worst tile points %.4f; %zu regions, worst volume %.4f, held %.4f\n",
                order.c_str(), o.tiles.size(), worst_tile, o.regions.size(), worst_volume, worst_held);
  }
}

// The passes prepare frames in parallel but consume them in log order: one thread or two, the
// same frames are accepted with the same poses, the same regions are reported and the committed
// tiles are the same bytes.
TEST_F(PipelineTest, ResultsAreIdenticalForOneAndTwoThreads) {
  tools::sim::SimConfig drive = SimBase(7);
  drive.scenario = {.changed = true, .dynamic = true};
  drive.drive_seed = 11;
  drive.max_frames = 60;
  Simulate(drive, *dir_ + "/threads.hdlog");
  std::vector<PipelineOutput> outs;
  std::vector<std::map<core::TileKey, std::string>> hashes;
  for (int threads : {1, 2}) {
    storage::Stores s = OpenStoreWithBaseMap("store-threads-" + std::to_string(threads), 1);
    const std::string log_id = Upload(s, *dir_ + "/threads.hdlog", "threads-1");
    PipelineInput in{s, s.tiles->GetMap("sim").value(), Projector(), "job-t", log_id};
    PipelineConfig cfg;
    cfg.num_threads = threads;
    auto out = RunPipeline(in, cfg);
    ASSERT_TRUE(out.ok()) << out.status().ToString();
    outs.push_back(std::move(*out));
    storage::TileQuery q;
    q.map_id = "sim";
    std::map<core::TileKey, std::string> h;
    const auto listed = s.tiles->ListTiles(q);
    ASSERT_TRUE(listed.ok());
    for (const auto& t : *listed) h[t.key] = t.exact_hash;
    hashes.push_back(std::move(h));
  }
  const auto& a = outs[0].result;
  const auto& b = outs[1].result;
  ASSERT_EQ(a.frames.size(), b.frames.size());
  EXPECT_GT(a.stats.frames_accepted, 0u);
  EXPECT_EQ(a.stats.frames_accepted, b.stats.frames_accepted);
  for (size_t i = 0; i < a.frames.size(); ++i) {
    EXPECT_EQ(a.frames[i].accepted, b.frames[i].accepted) << i;
    ASSERT_EQ(a.frames[i].alignment.has_value(), b.frames[i].alignment.has_value()) << i;
    if (a.frames[i].alignment) {
      EXPECT_TRUE(a.frames[i].alignment->transform.matrix() == b.frames[i].alignment->transform.matrix()) << i;
    }
  }
  ASSERT_EQ(outs[0].regions.size(), outs[1].regions.size());
  for (size_t i = 0; i < outs[0].regions.size(); ++i) {
    EXPECT_EQ(outs[0].regions[i].bbox_min, outs[1].regions[i].bbox_min);
    EXPECT_EQ(outs[0].regions[i].bbox_max, outs[1].regions[i].bbox_max);
  }
  EXPECT_EQ(outs[0].result.stats.points_dynamic, outs[1].result.stats.points_dynamic);
  EXPECT_EQ(hashes[0], hashes[1]) << "the committed tiles differ between 1 and 2 threads";
}

TEST_F(PipelineTest, TileCacheStaysWithinItsBound) {
  storage::Stores s = OpenStoreWithBaseMap("store3", 1);
  auto map = s.tiles->GetMap("sim").value();
  auto cache = MapSnapshot::Open(s.tiles, map, 1);  // smaller than any tile: one resident at a time
  ASSERT_TRUE(cache.ok());
  ASSERT_GE(cache->versions().size(), 2u);
  size_t largest = 0;
  for (const auto& [k, v] : cache->versions()) {
    auto t = cache->Get(k);
    ASSERT_TRUE(t.ok());
    ASSERT_TRUE(*t);
    largest = std::max(largest, EstimateTileBytes(**t));
    EXPECT_LE(cache->resident_bytes(), EstimateTileBytes(**t));
  }
  EXPECT_EQ(cache->loads(), cache->versions().size());
  EXPECT_EQ(cache->evictions(), cache->versions().size() - 1);
  EXPECT_LE(cache->peak_bytes(), largest);
  auto missing = cache->Get(core::TileKey{10000, 10000});
  ASSERT_TRUE(missing.ok());
  EXPECT_FALSE(*missing);
}

}  // namespace
}  // namespace hdmap::workers
