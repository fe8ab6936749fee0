// Change regions (core/change/change_regions.hpp): clustering of change cells, and the ledger
// that carries regions across drive logs (candidate -> confirmed after K logs).
#include <gtest/gtest.h>

#include <cstdio>
#include <map>

#include "core/synthetic_lidar.hpp"
#include "hdmap/core/change/change_accumulator.hpp"
#include "hdmap/core/change/change_regions.hpp"
#include "hdmap/core/geometry/ray_traversal.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::core {
namespace {

using testing::Box;
using testing::LidarModel;
using testing::Scan;
using testing::Scene;

ChangeCell Cell(int x, int y, int z, ChangeType type, uint32_t support = 24) {
  ChangeCell c;
  c.key = VoxelKey(x, y, z);
  c.type = type;
  c.hit_frames = c.observed_frames = 6;
  c.observed_looks = 6;  // every frame one look
  c.support = support;
  c.support_looks = support;
  c.confidence = 0.8;
  c.first_support_ns = 100 + x;
  c.last_support_ns = 200 + x;
  return c;
}

ChangeMask MaskOf(std::vector<ChangeCell> cells) {
  std::sort(cells.begin(), cells.end(),
            [](const ChangeCell& a, const ChangeCell& b) { return VoxelKeyLess(a.key, b.key); });
  return ChangeMask(0.5, 64.0, std::move(cells), {});
}

TEST(ClusterChanges, ConnectsTouchingCellsAndDescribesRegions) {
  // A 2x2x2 block of added cells straddling the tile border x = 64 m (cell 128), one isolated
  // removed cell, a diagonal chain of three removed cells, an unchanged cell.
  std::vector<ChangeCell> cells;
  for (int x = 127; x <= 128; ++x)
    for (int y = 0; y <= 1; ++y)
      for (int z = 0; z <= 1; ++z) cells.push_back(Cell(x, y, z, ChangeType::kAdded, x == 127 ? 8 : 28));
  cells.push_back(Cell(10, 10, 0, ChangeType::kRemoved));
  for (int i = 0; i < 3; ++i) cells.push_back(Cell(20 + i, 20 + i, 0, ChangeType::kRemoved));
  cells.push_back(Cell(0, 0, 0, ChangeType::kNone, 0));
  const ChangeMask mask = MaskOf(cells);

  auto regions = ClusterChanges(mask);
  ASSERT_TRUE(regions.ok());
  ASSERT_EQ(regions->size(), 2u);             // the isolated cell is below min_cells
  const ChangeRegion& chain = (*regions)[0];  // ordered by smallest key: x = 20 first
  const ChangeRegion& block = (*regions)[1];
  EXPECT_EQ(chain.type, ChangeType::kRemoved);
  EXPECT_EQ(chain.num_cells(), 3u);
  EXPECT_EQ(block.type, ChangeType::kAdded);
  EXPECT_EQ(block.num_cells(), 8u);
  EXPECT_DOUBLE_EQ(block.volume_m3, 8 * 0.125);
  EXPECT_TRUE(block.bbox_min.isApprox(Vec3(63.5, 0, 0)));
  EXPECT_TRUE(block.bbox_max.isApprox(Vec3(64.5, 1.0, 1.0)));
  EXPECT_TRUE(block.centroid.isApprox(Vec3(64.0, 0.5, 0.5)));
  ASSERT_EQ(block.tiles.size(), 2u);  // both sides of the tile border
  EXPECT_EQ(block.tiles[0], (TileKey{0, 0}));
  EXPECT_EQ(block.tiles[1], (TileKey{1, 0}));
  EXPECT_EQ(block.supporting_frames, 28u);
  EXPECT_EQ(block.first_seen_ns, 100 + 127);
  EXPECT_EQ(block.last_seen_ns, 200 + 128);

  // Face connectivity splits the diagonal chain into single cells, which are then too small.
  auto faces = ClusterChanges(mask, {6, 3, 0.8});
  ASSERT_TRUE(faces.ok());
  ASSERT_EQ(faces->size(), 1u);
  EXPECT_EQ((*faces)[0].num_cells(), 8u);
  EXPECT_FALSE(ClusterChanges(mask, {26, 0, 0.8}).ok());
}

TEST(ClusterChanges, MixedRegionsAreChanged) {
  std::vector<ChangeCell> cells = {Cell(0, 0, 0, ChangeType::kRemoved), Cell(1, 0, 0, ChangeType::kRemoved),
                                   Cell(2, 0, 0, ChangeType::kAdded), Cell(3, 0, 0, ChangeType::kAdded)};
  auto r = ClusterChanges(MaskOf(cells));
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 1u);
  EXPECT_EQ((*r)[0].type, ChangeType::kChanged);  // an object that moved a little
  // Added cells with "changed" ones (the road under a new box) stay added.
  cells = {Cell(0, 0, 0, ChangeType::kChanged), Cell(1, 0, 0, ChangeType::kAdded), Cell(2, 0, 0, ChangeType::kAdded)};
  r = ClusterChanges(MaskOf(cells));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ((*r)[0].type, ChangeType::kAdded);
}

TEST(ExplainUnreported, NamesTheThresholdEachUnreportedClusterMissed) {
  std::vector<ChangeCell> cells;
  for (int z = 0; z < 3; ++z) cells.push_back(Cell(0, 0, z, ChangeType::kRemoved));    // reported
  cells.push_back(Cell(20, 0, 0, ChangeType::kAdded));                                 // one cell
  for (int z = 0; z < 3; ++z) cells.push_back(Cell(40, 0, z, ChangeType::kAdded, 6));  // 6 looks
  // Two touching cells of no change type that disagree: unexplained in 2 of their 6 looks.
  for (int x = 60; x <= 61; ++x) {
    ChangeCell c = Cell(x, 0, 0, ChangeType::kNone, 0);
    c.confidence = 0;
    c.disagrees = true;
    c.unexplained_frames = 2;
    c.unexplained_looks = 2;
    cells.push_back(c);
  }
  const ChangeMask mask = MaskOf(cells);
  ChangeConfig change;
  ClusterConfig cluster;
  auto u = ExplainUnreported(mask, change, cluster);
  ASSERT_TRUE(u.ok());
  ASSERT_EQ(u->size(), 3u);  // the reported column is not listed
  const auto& single = (*u)[0];
  EXPECT_EQ(single.cluster.num_cells(), 1u);
  ASSERT_EQ(single.reasons.size(), 1u);
  EXPECT_EQ(single.reasons[0], "cluster.min_cells: 1 < 3");
  const auto& weak = (*u)[1];
  ASSERT_EQ(weak.reasons.size(), 1u);
  EXPECT_EQ(weak.reasons[0], "cluster.min_support_looks: 6 < 20");
  const auto& disagreeing = (*u)[2];
  EXPECT_EQ(disagreeing.cluster.type, ChangeType::kNone);
  EXPECT_EQ(disagreeing.cluster.num_cells(), 2u);
  EXPECT_NEAR(disagreeing.best_ratio, 2.0 / 6.0, 1e-12);
  ASSERT_EQ(disagreeing.reasons.size(), 2u);
  EXPECT_EQ(disagreeing.reasons[0], "change.added_min_ratio: 0.333 < 0.6");
  EXPECT_EQ(disagreeing.reasons[1], "change.min_support_looks: 2 < 3");
  cluster.connectivity = 5;
  EXPECT_FALSE(ExplainUnreported(mask, change, cluster).ok());
}

TEST(ClusterChanges, NearbyRegionsMergeAndWeaklySupportedOnesAreDropped) {
  // Two removed columns of 3 cells with 3 empty cells (1.5 m) between them (a sign's post and
  // plate), a third column 5 empty cells (2.5 m) further, an added patch seen in 6 frames only.
  std::vector<ChangeCell> cells;
  for (int z = 0; z < 3; ++z) {
    cells.push_back(Cell(0, 0, z, ChangeType::kRemoved));
    cells.push_back(Cell(0, 0, z + 6, ChangeType::kRemoved));
    cells.push_back(Cell(0, 0, z + 14, ChangeType::kRemoved));
    cells.push_back(Cell(40, 0, z, ChangeType::kAdded, 6));
  }
  const ChangeMask mask = MaskOf(cells);
  auto r = ClusterChanges(mask);  // defaults: merge_gap_m 2.0 (4 cells), min_support_looks 20
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 2u);
  EXPECT_EQ((*r)[0].num_cells(), 6u);  // post and plate: one region
  EXPECT_TRUE((*r)[0].bbox_min.isApprox(Vec3(0, 0, 0)));
  EXPECT_TRUE((*r)[0].bbox_max.isApprox(Vec3(0.5, 0.5, 4.5)));
  EXPECT_EQ((*r)[0].type, ChangeType::kRemoved);
  EXPECT_EQ((*r)[1].num_cells(), 3u);  // 2.5 m away: its own region
  EXPECT_TRUE((*r)[1].bbox_min.isApprox(Vec3(0, 0, 7)));
  // Merging is transitive: with a 2.5 m gap all three columns are one region.
  ClusterConfig wide;
  wide.merge_gap_m = 2.5;
  r = ClusterChanges(mask, wide);
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 1u);
  EXPECT_EQ((*r)[0].num_cells(), 9u);
  // Without merging and support floor: four regions (the 6-frame patch included).
  ClusterConfig plain;
  plain.merge_gap_m = 0.0;
  plain.min_support_looks = 0;
  r = ClusterChanges(mask, plain);
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 4u);
  EXPECT_EQ((*r)[3].type, ChangeType::kAdded);
  EXPECT_EQ((*r)[3].supporting_frames, 6u);
  ClusterConfig bad;
  bad.merge_gap_m = -1.0;
  EXPECT_FALSE(ClusterChanges(mask, bad).ok());
}

TEST(ClusterChanges, MergingMeasuresTheGapBetweenCellsNotBetweenBoxes) {
  // A removed wall running diagonally (a rotated building) whose box spans 20 x 20 cells, a removed
  // car-sized patch inside that box but 6 empty cells (3 m) from the nearest wall cell, and a sign's
  // plate 3 empty cells (1.5 m) from the wall's end.
  std::vector<ChangeCell> cells;
  for (int i = 0; i < 20; ++i)
    for (int z = 0; z < 2; ++z) cells.push_back(Cell(i, i, z, ChangeType::kRemoved));
  for (int x = 15; x < 17; ++x)
    for (int y = 2; y < 4; ++y) cells.push_back(Cell(x, y, 0, ChangeType::kRemoved));
  for (int y = 0; y < 3; ++y) cells.push_back(Cell(23, 19 + y, 1, ChangeType::kRemoved));
  const ChangeMask mask = MaskOf(cells);
  auto r = ClusterChanges(mask);  // merge_gap_m 2.0: 4 empty cells
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 2u);
  EXPECT_EQ((*r)[0].num_cells(), 43u);  // the wall and the plate
  EXPECT_TRUE((*r)[0].bbox_max.isApprox(Vec3(12, 11, 1)));
  EXPECT_EQ((*r)[1].num_cells(), 4u);  // the patch stays apart, though the wall's box holds it
  EXPECT_TRUE((*r)[1].bbox_min.isApprox(Vec3(7.5, 1, 0)));
  // A gap that reaches the patch from the wall's nearest cell.
  ClusterConfig wide;
  wide.merge_gap_m = 3.0;
  r = ClusterChanges(mask, wide);
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 1u);
  EXPECT_EQ((*r)[0].num_cells(), 47u);
}

TEST(ClusterChanges, JoinedCellsMakeNoRegionOnTheirOwn) {
  // Two removed cells with one joined neighbour (a change only beside them: few_frames_join) stay
  // below min_cells 3; with a third cell of their own the region holds all four.
  std::vector<ChangeCell> cells = {Cell(0, 0, 0, ChangeType::kRemoved), Cell(0, 0, 1, ChangeType::kRemoved),
                                   Cell(0, 0, 2, ChangeType::kRemoved, 6)};
  cells.back().joined = true;
  auto r = ClusterChanges(MaskOf(cells));
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->empty());
  cells.push_back(Cell(0, 1, 0, ChangeType::kRemoved));
  r = ClusterChanges(MaskOf(cells));
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 1u);
  EXPECT_EQ((*r)[0].num_cells(), 4u);
}

// --- Persistence over real drives ----------------------------------------------------------

const Vec3 kStart(-18, 0, 1.8), kEnd(18, 0, 1.8);
constexpr int kFrames = 14;

// 32 beams, 0.5° azimuth steps (23k rays per scan).
LidarModel Lidar() {
  LidarModel l;
  l.azimuth_step_deg = 0.5;
  return l;
}

Scene Base() {
  Scene s = testing::StreetBlock();
  s.boxes.push_back({Vec3(-12, -6.2, 0), Vec3(-10.8, -5.0, 1.0), Vec3::Zero(), false, "parcel"});
  return s;
}

Scene WithParcel() {
  Scene s = Base();
  s.boxes.push_back({Vec3(4, 5.0, 0), Vec3(5.4, 6.4, 1.3), Vec3::Zero(), false, "new_parcel"});
  return s;
}

Scene WithoutPole() {
  Scene s = Base();
  for (size_t i = 0; i < s.cylinders.size(); ++i) {
    if (std::abs(s.cylinders[i].x - 5.0) < 1e-9) {
      s.cylinders.erase(s.cylinders.begin() + static_cast<long>(i));
      break;
    }
  }
  return s;
}

FrameQuality Good() {
  FrameQuality q;
  q.covariance = Mat6::Identity() * 1e-6;
  return q;
}

// The map as the pipeline builds it: the base drive's points in the NDT layers, and its own
// evidence (hits, seen-through counts) in the evidence layer.
const std::map<TileKey, Tile>& Map() {
  static const std::map<TileKey, Tile> tiles = [] {
    std::map<TileKey, Tile> t;
    const auto scans = testing::Drive(Base(), Lidar(), kStart, kEnd, kFrames, 10.0, 1);
    for (const Scan& s : scans) InsertIntoTiles(s.points, "base", TileConfig{}, &t);
    auto acc = std::move(ChangeAccumulator::Create({})).value();
    for (const auto& [k, tile] : t) EXPECT_TRUE(acc.AddMapTile(tile).ok());
    for (const Scan& s : scans) EXPECT_TRUE(acc.AddFrame(s.points, s.origin, 1, Good()).ok());
    for (const KeyedEvidence& e : acc.Finish().EvidenceDelta()) {
      EXPECT_TRUE(t.at(TileGrid(64.0).KeyOf(VoxelCentre(e.key, 0.5))).AddEvidence(e.key, e.cell).ok());
    }
    return t;
  }();
  return tiles;
}

struct LogResult {
  ChangeMask mask;
  std::vector<ChangeRegion> regions;
};

// One log through the change detector; `ledger` (optional) seeds the cells it tracks.
LogResult RunLog(const Scene& world, unsigned seed, const ChangeLedger* ledger = nullptr) {
  auto acc = std::move(ChangeAccumulator::Create({})).value();
  for (const auto& [k, t] : Map()) EXPECT_TRUE(acc.AddMapTile(t).ok());
  if (ledger) {
    EXPECT_TRUE(acc.SeedCells(ledger->TrackedCellCentres()).ok());
  }
  const FrameQuality q = Good();
  int64_t stamp = static_cast<int64_t>(seed) * 1'000'000'000'000;
  for (const Scan& s : testing::Drive(world, Lidar(), kStart, kEnd, kFrames, 10.0, seed)) {
    EXPECT_TRUE(acc.AddFrame(s.points, s.origin, stamp += 100'000'000, q).ok());
  }
  LogResult r{acc.Finish(), {}};
  // A short synthetic drive (kFrames frames): the support floor (20 frames = 2 s at 10 Hz by
  // default) is scaled to it.
  ClusterConfig cc;
  cc.min_support_looks = 10;
  r.regions = std::move(ClusterChanges(r.mask, cc)).value();
  for (const auto& g : r.regions) {
    std::printf("[ledger] log seed %u: %s region centroid=(%.2f %.2f %.2f) cells=%u frames=%u conf=%.2f\n", seed,
                ChangeTypeName(g.type), g.centroid.x(), g.centroid.y(), g.centroid.z(), g.num_cells(),
                g.supporting_frames, g.confidence);
  }
  return r;
}

TEST(ChangeLedger, ChangeSeenInOneOfThreeLogsStaysCandidate) {
  // K = 2. The parcel appears in log A only; logs B and C drive past the same spot without it.
  auto ledger = std::move(ChangeLedger::Create({.confirm_logs = 2}, 0.5)).value();
  const LogResult a = RunLog(WithParcel(), 11);
  ASSERT_EQ(a.regions.size(), 1u);
  EXPECT_EQ(a.regions[0].type, ChangeType::kAdded);
  auto ua = ledger.AddLog("log-a", a.regions, &a.mask);
  ASSERT_TRUE(ua.ok());
  ASSERT_EQ(ua->created.size(), 1u);
  const uint64_t id = ua->created[0];
  EXPECT_EQ(ledger.Find(id)->status, RegionStatus::kCandidate);
  const LogResult b = RunLog(Base(), 12, &ledger);
  EXPECT_TRUE(b.regions.empty());
  ASSERT_TRUE(ledger.AddLog("log-b", b.regions, &b.mask).ok());
  const LogResult c = RunLog(Base(), 13, &ledger);
  EXPECT_TRUE(c.regions.empty());
  auto uc = ledger.AddLog("log-c", c.regions, &c.mask);
  ASSERT_TRUE(uc.ok());
  const TrackedRegion* r = ledger.Find(id);
  ASSERT_NE(r, nullptr);
  std::printf("[ledger] parcel in 1 of 3 logs: status=%s supporting=%zu contradicting=%zu\n",
              RegionStatusName(r->status), r->supporting_logs.size(), r->contradicting_logs.size());
  EXPECT_EQ(r->status, RegionStatus::kCandidate);
  EXPECT_EQ(r->supporting_logs, std::vector<std::string>{"log-a"});
  EXPECT_EQ(r->contradicting_logs, (std::vector<std::string>{"log-b", "log-c"}));
  EXPECT_EQ(ledger.regions().size(), 1u);
  EXPECT_EQ(ledger.RegionAt(VoxelCentre(a.regions[0].cells[0], 0.5)), id);
  EXPECT_EQ(ledger.RegionAt(Vec3(-30, 0, 0)), 0u);

  // With automatic dismissal after two contradicting logs, the same history dismisses it.
  auto strict = std::move(ChangeLedger::Create({.confirm_logs = 2, .dismiss_after_contradictions = 2}, 0.5)).value();
  ASSERT_TRUE(strict.AddLog("log-a", a.regions, &a.mask).ok());
  ASSERT_TRUE(strict.AddLog("log-b", b.regions, &b.mask).ok());
  auto dismissed = strict.AddLog("log-c", c.regions, &c.mask);
  ASSERT_TRUE(dismissed.ok());
  EXPECT_EQ(dismissed->dismissed, std::vector<uint64_t>{id});
  EXPECT_EQ(strict.RegionAt(VoxelCentre(a.regions[0].cells[0], 0.5)), 0u);
}

TEST(ChangeLedger, ChangeSeenInTwoLogsIsConfirmedAndKeepsItsId) {
  auto ledger = std::move(ChangeLedger::Create({.confirm_logs = 2}, 0.5)).value();
  const LogResult a = RunLog(WithoutPole(), 21);
  ASSERT_EQ(a.regions.size(), 1u);
  EXPECT_EQ(a.regions[0].type, ChangeType::kRemoved);
  auto ua = ledger.AddLog("log-a", a.regions, &a.mask);
  ASSERT_TRUE(ua.ok());
  const uint64_t id = ua->created.at(0);
  EXPECT_EQ(ledger.Find(id)->status, RegionStatus::kCandidate);
  const LogResult b = RunLog(WithoutPole(), 22, &ledger);
  ASSERT_EQ(b.regions.size(), 1u);
  auto ub = ledger.AddLog("log-b", b.regions, &b.mask);
  ASSERT_TRUE(ub.ok());
  EXPECT_TRUE(ub->created.empty());
  EXPECT_EQ(ub->region_of_detection, std::vector<uint64_t>{id});  // same region, same id
  EXPECT_EQ(ub->confirmed, std::vector<uint64_t>{id});
  EXPECT_EQ(ledger.Find(id)->status, RegionStatus::kConfirmed);
  uint32_t twice = 0;
  for (const auto& cell : ledger.Find(id)->cells) twice += cell.logs == 2;
  std::printf("[ledger] pole removed in logs a, b: status=%s cells=%zu (in both logs: %u)\n",
              RegionStatusName(ledger.Find(id)->status), ledger.Find(id)->cells.size(), twice);
  EXPECT_GT(twice, 0u);

  // A third log without the change contradicts it, but a confirmed region stays confirmed.
  const LogResult c = RunLog(Base(), 23, &ledger);
  auto uc = ledger.AddLog("log-c", c.regions, &c.mask);
  ASSERT_TRUE(uc.ok());
  EXPECT_EQ(uc->contradicted, std::vector<uint64_t>{id});
  EXPECT_EQ(ledger.Find(id)->status, RegionStatus::kConfirmed);

  // Applying a log again changes nothing (idempotent jobs).
  const std::vector<TrackedRegion> before = ledger.regions();
  auto again = ledger.AddLog("log-b", b.regions, &b.mask);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->already_applied);
  ASSERT_EQ(ledger.regions().size(), before.size());
  EXPECT_EQ(ledger.regions()[0].supporting_logs, before[0].supporting_logs);
  EXPECT_EQ(ledger.regions()[0].cells.size(), before[0].cells.size());

  // The ledger survives a round trip through its plain data (what the store persists).
  std::vector<std::string> applied(ledger.applied_logs().begin(), ledger.applied_logs().end());
  auto restored = ChangeLedger::FromRegions({.confirm_logs = 2}, 0.5, ledger.regions(), applied, ledger.next_id());
  ASSERT_TRUE(restored.ok());
  EXPECT_EQ(restored->regions().size(), 1u);
  EXPECT_EQ(restored->RegionAt(VoxelCentre(a.regions[0].cells[0], 0.5)), id);
  EXPECT_TRUE(restored->AddLog("log-a", a.regions)->already_applied);
}

TEST(ChangeLedger, KOneConfirmsAtOnceAndOverlapsMerge) {
  auto ledger = std::move(ChangeLedger::Create({.confirm_logs = 1}, 0.5)).value();
  ChangeRegion left, right, both;
  for (int x = 0; x < 3; ++x) left.cells.push_back(VoxelKey(x, 0, 0));
  for (int x = 10; x < 13; ++x) right.cells.push_back(VoxelKey(x, 0, 0));
  for (int x = 2; x < 11; ++x) both.cells.push_back(VoxelKey(x, 0, 0));
  for (ChangeRegion* r : {&left, &right, &both}) {
    r->type = ChangeType::kAdded;
    r->bbox_min = r->cells.front().cast<double>() * 0.5;
    r->bbox_max = r->cells.back().cast<double>() * 0.5 + Vec3::Constant(0.5);
  }
  auto u1 = ledger.AddLog("one", {left, right});
  ASSERT_TRUE(u1.ok());
  EXPECT_EQ(u1->confirmed.size(), 2u);
  // A later detection spanning both merges them into the older one.
  auto u2 = ledger.AddLog("two", {both});
  ASSERT_TRUE(u2.ok());
  EXPECT_EQ(u2->merged_away.size(), 1u);
  ASSERT_EQ(ledger.regions().size(), 1u);
  EXPECT_EQ(ledger.regions()[0].id, u1->region_of_detection[0]);
  EXPECT_EQ(ledger.regions()[0].cells.size(), 13u);
  EXPECT_EQ(ledger.regions()[0].supporting_logs, (std::vector<std::string>{"one", "two"}));
  // Incompatible types do not match: a removal elsewhere is its own region.
  ChangeRegion removal = left;
  removal.type = ChangeType::kRemoved;
  auto u3 = ledger.AddLog("three", {removal});
  ASSERT_TRUE(u3.ok());
  EXPECT_EQ(u3->created.size(), 1u);
  // Bad input.
  EXPECT_FALSE(ledger.AddLog("", {}).ok());
  EXPECT_FALSE(ChangeLedger::Create({.confirm_logs = 0}, 0.5).ok());
  EXPECT_FALSE(ChangeLedger::FromRegions({}, 0.5, {TrackedRegion{}}, {}, 5).ok());
}

}  // namespace
}  // namespace hdmap::core
