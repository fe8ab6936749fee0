// Change detection (core/change): change masks against a tiled map, frame gating, clustering
// into regions and persistence across drives, on synthetic streets with known changes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <map>
#include <optional>
#include <set>
#include <tuple>

#include "core/synthetic_lidar.hpp"
#include "hdmap/core/change/change_accumulator.hpp"
#include "hdmap/core/change/change_regions.hpp"
#include "hdmap/core/dynamic/dynamic_accumulator.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "testing/scenes.hpp"

namespace hdmap::core {
namespace {

using testing::Box;
using testing::Cylinder;
using testing::LidarModel;
using testing::Scan;
using testing::Scene;

const Vec3 kStart(-18, 0, 1.8), kEnd(18, 0, 1.8);
constexpr int kFrames = 16;

// The base world: a street with poles and two parcels (boxes) on the pavement.
Scene BaseWorld() {
  Scene s = testing::StreetBlock();
  s.boxes.push_back({Vec3(8, 4.5, 0), Vec3(9.2, 5.7, 1.2), Vec3::Zero(), false, "parcel_moved"});
  s.boxes.push_back({Vec3(-12, -6.2, 0), Vec3(-10.8, -5.0, 1.0), Vec3::Zero(), false, "parcel_kept"});
  return s;
}

struct Truth {
  std::string name;
  ChangeType type;
  Vec3 lo, hi;
  bool moved = false;  ///< part of a moved object: "changed" is a right answer too
};

// The changed world: pole_n at x = -7 removed, a parcel added, the other parcel moved 3 m.
Scene ChangedWorld(std::vector<Truth>* truth) {
  Scene s = BaseWorld();
  for (size_t i = 0; i < s.cylinders.size(); ++i) {
    if (std::abs(s.cylinders[i].x + 7.0) < 1e-9 && s.cylinders[i].y > 0) {
      const Cylinder c = s.cylinders[i];
      if (truth) {
        truth->push_back({"removed_pole", ChangeType::kRemoved, Vec3(c.x - c.radius, c.y - c.radius, c.z0),
                          Vec3(c.x + c.radius, c.y + c.radius, c.z1)});
      }
      s.cylinders.erase(s.cylinders.begin() + static_cast<long>(i));
      break;
    }
  }
  s.boxes.push_back({Vec3(2, -6.0, 0), Vec3(3.2, -4.8, 1.2), Vec3::Zero(), false, "parcel_added"});
  if (truth) truth->push_back({"added_parcel", ChangeType::kAdded, Vec3(2, -6.0, 0), Vec3(3.2, -4.8, 1.2)});
  for (Box& b : s.boxes) {
    if (b.name != "parcel_moved") continue;
    if (truth) truth->push_back({"moved_parcel_old", ChangeType::kRemoved, b.lo, b.hi, true});
    b.lo.x() += 3.0;
    b.hi.x() += 3.0;
    if (truth) truth->push_back({"moved_parcel_new", ChangeType::kAdded, b.lo, b.hi, true});
  }
  return s;
}

// 32 beams, 0.5° azimuth steps (23k rays per scan).
LidarModel Lidar() {
  LidarModel l;
  l.azimuth_step_deg = 0.5;
  return l;
}

std::vector<Scan> DriveOf(const Scene& scene, unsigned seed, int frames = kFrames) {
  return testing::Drive(scene, Lidar(), kStart, kEnd, frames, 10.0, seed);
}

// The map: every point of a drive through the base world, in real tiles (NDT 2 m and 1 m).
std::map<TileKey, Tile> BuildMap(const std::vector<Scan>& scans) {
  std::map<TileKey, Tile> tiles;
  for (const Scan& s : scans) InsertIntoTiles(s.points, "base", TileConfig{}, &tiles);
  return tiles;
}

const std::map<TileKey, Tile>& BaseMap() {
  static const std::map<TileKey, Tile> tiles = BuildMap(DriveOf(BaseWorld(), 1));
  return tiles;
}

FrameQuality GoodQuality() {
  FrameQuality q;
  q.converged = true;
  q.covariance = Mat6::Identity() * 1e-6;  // σ = 1 mm, 1 mrad
  q.nvtl = 3.0;
  return q;
}

ChangeAccumulator NewAccumulator(const std::map<TileKey, Tile>& tiles, const ChangeConfig& config = {}) {
  auto acc = ChangeAccumulator::Create(config);
  EXPECT_TRUE(acc.ok()) << acc.status().ToString();
  ChangeAccumulator a = std::move(acc).value();
  for (const auto& [key, tile] : tiles) EXPECT_TRUE(a.AddMapTile(tile).ok());
  return a;
}

ChangeMask RunChange(const std::map<TileKey, Tile>& tiles, const std::vector<Scan>& scans,
                     const ChangeConfig& config = {}, const FrameQuality& q = GoodQuality()) {
  ChangeAccumulator acc = NewAccumulator(tiles, config);
  int64_t stamp = 1'000'000'000;
  for (const Scan& s : scans) EXPECT_TRUE(acc.AddFrame(s.points, s.origin, stamp += 100'000'000, q).ok());
  return acc.Finish();
}

// These synthetic drives weigh every frame 1 look over 16–30 frames, a fraction of a real pass
// by an object (the default support floor is 20 looks, 20 m of travel): the floor is scaled to them.
ClusterConfig ShortDriveClusters() {
  ClusterConfig c;
  c.min_support_looks = 10;
  return c;
}

std::vector<ChangeRegion> Regions(const ChangeMask& mask) {
  auto r = ClusterChanges(mask, ShortDriveClusters());
  EXPECT_TRUE(r.ok());
  return r.ok() ? r.value() : std::vector<ChangeRegion>{};
}

// Issue 7's matching rule: box IoU >= 0.1, or the centroid inside the truth box dilated by 0.5 m.
bool Matches(const ChangeRegion& r, const Truth& t) {
  const Vec3 lo = t.lo - Vec3::Constant(0.5), hi = t.hi + Vec3::Constant(0.5);
  const bool inside = (r.centroid.array() >= lo.array()).all() && (r.centroid.array() <= hi.array()).all();
  return inside || BoxIoU(r.bbox_min, r.bbox_max, t.lo, t.hi) >= 0.1;
}

void PrintRegions(const char* tag, const std::vector<ChangeRegion>& regions) {
  for (const auto& r : regions) {
    std::printf(
        "[%s] %-7s centroid=(%.2f %.2f %.2f) bbox=(%.1f %.1f %.1f)-(%.1f %.1f %.1f) cells=%u (+%u -%u ~%u) "
        "vol=%.3f m3 conf=%.2f frames=%u tiles=%zu\n",
        tag, ChangeTypeName(r.type), r.centroid.x(), r.centroid.y(), r.centroid.z(), r.bbox_min.x(), r.bbox_min.y(),
        r.bbox_min.z(), r.bbox_max.x(), r.bbox_max.y(), r.bbox_max.z(), r.num_cells(), r.cells_added, r.cells_removed,
        r.cells_changed, r.volume_m3, r.confidence, r.supporting_frames, r.tiles.size());
  }
}

const std::vector<Scan>& ChangedDrive() {
  static const std::vector<Scan> scans = DriveOf(ChangedWorld(nullptr), 2);
  return scans;
}

TEST(ChangeDetector, FindsRemovedPoleAddedParcelAndMovedParcel) {
  std::vector<Truth> truth;
  ChangedWorld(&truth);
  ChangeAccumulator acc = NewAccumulator(BaseMap());
  const std::clock_t t0 = std::clock();
  size_t points = 0, rays = 0;
  int64_t stamp = 1'000'000'000;
  for (const Scan& s : ChangedDrive()) {
    auto st = acc.AddFrame(s.points, s.origin, stamp += 100'000'000, GoodQuality());
    ASSERT_TRUE(st.ok());
    EXPECT_EQ(st->gate, FrameGate::kUsed);
    points += st->points;
    rays += st->rays;
  }
  const double cpu_ms = 1000.0 * static_cast<double>(std::clock() - t0) / CLOCKS_PER_SEC;
  std::printf("[change] CPU %.2f ms/frame (1 thread), %zu points and %zu rays per frame, accumulator %.2f MB\n",
              cpu_ms / ChangedDrive().size(), points / ChangedDrive().size(), rays / ChangedDrive().size(),
              acc.MemoryBytes() / 1e6);
  const ChangeMask mask = acc.Finish();
  const auto regions = Regions(mask);
  PrintRegions("change", regions);
  std::printf("[change] frames used=%zu observed cells=%zu changed cells: added=%zu removed=%zu changed=%zu\n",
              mask.stats().frames_by_gate[0], mask.stats().observed_cells, mask.stats().added, mask.stats().removed,
              mask.stats().changed);
  // Every truth is found by a region of its type (a moved object: also "changed"), and every
  // region matches a truth.
  size_t matched_regions = 0;
  for (const Truth& t : truth) {
    bool found = false;
    for (const auto& r : regions) {
      found = found || (Matches(r, t) && (r.type == t.type || (t.moved && r.type == ChangeType::kChanged)));
    }
    EXPECT_TRUE(found) << t.name;
  }
  for (const auto& r : regions) {
    bool any = false;
    for (const Truth& t : truth) any = any || Matches(r, t);
    matched_regions += any;
    EXPECT_TRUE(any) << "false region at " << r.centroid.transpose();
  }
  std::printf("[change] truths=%zu regions=%zu matched=%zu (precision %.2f)\n", truth.size(), regions.size(),
              matched_regions, regions.empty() ? 0.0 : static_cast<double>(matched_regions) / regions.size());
  for (const auto& r : regions) {
    EXPECT_GT(r.confidence, 0.5);
    EXPECT_GE(r.supporting_frames, 3u);
    ASSERT_FALSE(r.tiles.empty());
    EXPECT_EQ(r.tiles.front(), TileGrid(64.0).KeyOf(r.centroid));
  }

  // The log's evidence delta merges into real tiles (what the worker does in unchanged areas).
  std::map<TileKey, Tile> tiles = BaseMap();
  const auto delta = mask.EvidenceDelta();
  ASSERT_FALSE(delta.empty());
  uint64_t hits = 0, misses = 0;
  for (const KeyedEvidence& e : delta) {
    ASSERT_TRUE(tiles.at(TileGrid(64.0).KeyOf(VoxelCentre(e.key, 0.5))).AddEvidence(e.key, e.cell).ok());
    hits += e.cell.hits;
    misses += e.cell.misses;
  }
  uint64_t tile_hits = 0, tile_misses = 0;
  for (const auto& [k, t] : tiles)
    for (const KeyedEvidence& e : t.SortedEvidence()) tile_hits += e.cell.hits, tile_misses += e.cell.misses;
  EXPECT_EQ(tile_hits, hits);
  EXPECT_EQ(tile_misses, misses);
  EXPECT_GT(misses, 0u);
}

TEST(ChangeDetector, SurfacesUncoveredByARemovedScreenAreNotAdded) {
  // A 2.5 m screen along the street hides a box and the pavement behind it from the mapping
  // drive; the screen is gone in the new drive. The box and the pavement are new visibility,
  // not added surface: only the screen's removal is a change.
  Scene base = testing::StreetBlock();
  base.boxes.push_back({Vec3(-12, 4.0, 0), Vec3(8, 4.3, 2.5), Vec3::Zero(), false, "screen"});
  base.boxes.push_back({Vec3(-3, 5.5, 0), Vec3(1, 6.5, 1.2), Vec3::Zero(), false, "hidden_box"});
  Scene changed = base;
  changed.boxes.pop_back();
  changed.boxes.pop_back();
  changed.boxes.push_back({Vec3(-3, 5.5, 0), Vec3(1, 6.5, 1.2), Vec3::Zero(), false, "hidden_box"});
  const auto map = BuildMap(DriveOf(base, 1));
  const auto drive = DriveOf(changed, 2);
  auto count_added_behind = [](const ChangeMask& mask) {
    size_t n = 0;
    for (const ChangeCell& c : mask.Changes()) {
      const double y = (c.key.y() + 0.5) * mask.resolution();
      n += c.type == ChangeType::kAdded && y > 4.3 && y < 9.0;
    }
    return n;
  };
  const ChangeMask mask = RunChange(map, drive);
  const auto regions = Regions(mask);
  PrintRegions("uncovered", regions);
  ChangeConfig counted;
  counted.ignore_disoccluded = false;
  const ChangeMask naive = RunChange(map, drive, counted);
  const auto naive_regions = Regions(naive);
  PrintRegions("uncovered-naive", naive_regions);
  std::printf("[uncovered] added cells behind the screen: %zu (counting disoccluded hits: %zu)\n",
              count_added_behind(mask), count_added_behind(naive));
  // Measured (seeds 1, 2): 55 added cells behind the screen with the rule, 304 without. The rest
  // are pavement cells whose rays met the screen's map surface only in cells this frame hit
  // (its foot, now road).
  EXPECT_GT(count_added_behind(naive), 200u);
  EXPECT_LT(count_added_behind(mask) * 4, count_added_behind(naive));
  // One region (the pieces merge), and it is the screen's: its centroid lies in the screen's box.
  ASSERT_EQ(regions.size(), 1u);
  EXPECT_GE(regions[0].cells_removed, 200u);
  EXPECT_LT(regions[0].centroid.y(), 4.3 + 0.5);
  EXPECT_GT(regions[0].centroid.y(), 4.0 - 0.5);
}

TEST(ChangeDetector, WeakNewSurfaceTouchingAnAddedCellJoinsIt) {
  // The added parcel's far side and edges are seen by few points and many grazing rays: below
  // added_min_ratio. Hysteresis lets such a cell join the added cell it touches, one step; the
  // strong cells stay as they are and no weak cell far from a change is reported.
  std::vector<Truth> truth;
  ChangedWorld(&truth);
  ChangeConfig off;
  off.grow_ratio_factor = 0.0;
  const ChangeMask strong = RunChange(BaseMap(), ChangedDrive(), off);
  const ChangeMask grown = RunChange(BaseMap(), ChangedDrive());
  const ChangeConfig cfg;
  auto in_box = [](const ChangeCell& c, const Truth& t, double pad) {
    const Vec3 p = VoxelCentre(c.key, 0.5);
    return (p.array() >= (t.lo.array() - pad)).all() && (p.array() <= (t.hi.array() + pad)).all();
  };
  auto is_new = [](const ChangeCell* c) {
    return c != nullptr && (c->type == ChangeType::kAdded || c->type == ChangeType::kChanged);
  };
  size_t strong_new = 0, grown_new = 0, joined = 0, joined_at_truth = 0;
  for (const ChangeCell& c : strong.cells()) {
    const ChangeCell* g = grown.Find(c.key);
    ASSERT_NE(g, nullptr);
    if (c.type != ChangeType::kNone) {
      EXPECT_EQ(g->type, c.type);  // strong cells keep their type
      EXPECT_EQ(g->support, c.support);
    }
    strong_new += is_new(&c);
    grown_new += is_new(g);
    if (c.type != ChangeType::kNone || !is_new(g)) continue;
    ++joined;
    // A joined cell has weak evidence of its own and touches a strong new-surface cell.
    EXPECT_GE(g->unexplained_looks, cfg.grow_min_looks);
    EXPECT_GE(g->unexplained_looks, cfg.grow_ratio_factor * cfg.added_min_ratio * g->observed_looks);
    EXPECT_TRUE(g->unexplained_looks < cfg.min_support_looks ||
                g->unexplained_looks < cfg.added_min_ratio * g->observed_looks);  // weak, not strong
    bool touches = false;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) touches = touches || is_new(strong.Find(c.key + VoxelKey(dx, dy, dz)));
    EXPECT_TRUE(touches) << c.key.transpose();
    for (const Truth& t : truth) {
      if (t.type == ChangeType::kAdded && in_box(c, t, 0.5)) {
        ++joined_at_truth;
        break;
      }
    }
  }
  std::printf("[grow] new-surface cells: %zu strong, %zu with hysteresis (%zu joined, %zu at an added truth)\n",
              strong_new, grown_new, joined, joined_at_truth);
  EXPECT_GT(joined, 0u);
  EXPECT_EQ(grown_new, strong_new + joined);
  EXPECT_GE(2 * joined_at_truth, joined);  // mostly at the added objects
  // The regions do not change in number: joined cells touch a change.
  EXPECT_EQ(Regions(grown).size(), Regions(strong).size());
}

// The base map with an evidence layer as `hdmapctl map build` fills it: per frame and 0.5 m
// cell, one hit where the drive had points (no misses: the rule below needs "never seen through").
std::map<TileKey, Tile> WithHitEvidence(std::map<TileKey, Tile> tiles, const std::vector<Scan>& scans) {
  int64_t t = 1'000'000'000;
  for (const Scan& s : scans) {
    std::set<std::tuple<int, int, int>> cells;
    for (const Vec3& p : s.points) {
      const VoxelKey k = (p / 0.5).array().floor().cast<int>();
      if (!cells.insert({k.x(), k.y(), k.z()}).second) continue;
      for (auto& [key, tile] : tiles) {
        if (tile.Owns(k, 0.5)) {
          EXPECT_TRUE(tile.AddEvidence(k, EvidenceCell{1, 0, t}).ok());
          break;
        }
      }
    }
    t += 100'000'000;
  }
  return tiles;
}

TEST(ChangeDetector, MapSurfaceTheMappingLogsSawThroughHidesNothing) {
  // The screen of SurfacesUncoveredByARemovedScreenAreNotAdded, but the map's evidence layer says
  // its logs saw through the screen's cells in 9 of 10 frames (as they see through traffic merged
  // into a map). Then the screen hid nothing from them: what the new drive sees behind it is new
  // surface, not new visibility, and the screen's cells are never "removed".
  Scene base = testing::StreetBlock();
  base.boxes.push_back({Vec3(-12, 4.0, 0), Vec3(8, 4.3, 2.5), Vec3::Zero(), false, "screen"});
  Scene changed = testing::StreetBlock();
  changed.boxes.push_back({Vec3(-3, 5.5, 0), Vec3(1, 6.5, 1.2), Vec3::Zero(), false, "box_behind"});
  const auto solid = BuildMap(DriveOf(base, 1));
  auto seen_through = solid;
  size_t marked = 0;
  for (auto& [key, tile] : seen_through) {
    for (int x = -26; x < 18; ++x)
      for (int y = 7; y <= 8; ++y)
        for (int z = 1; z < 6; ++z) {
          const VoxelKey k(x, y, z);  // the screen's cells and those its Gaussians reach, above the road's
          if (!tile.Owns(k, 0.5)) continue;
          ASSERT_TRUE(tile.AddEvidence(k, EvidenceCell{1, 9, 1'000'000'000}).ok());
          ++marked;
        }
  }
  ASSERT_EQ(marked, 440u);
  const auto drive = DriveOf(changed, 2);
  auto count = [](const ChangeMask& mask, ChangeType type, double y_lo, double y_hi) {
    size_t n = 0;
    for (const ChangeCell& c : mask.Changes()) {
      const double y = (c.key.y() + 0.5) * mask.resolution();
      n += c.type == type && y > y_lo && y < y_hi;
    }
    return n;
  };
  const ChangeMask hidden = RunChange(solid, drive), not_hidden = RunChange(seen_through, drive);
  const size_t behind_hidden = count(hidden, ChangeType::kAdded, 4.5, 9.0);
  const size_t behind_seen = count(not_hidden, ChangeType::kAdded, 4.5, 9.0);
  std::printf("[seen-through] added cells behind the screen: %zu when it hid them, %zu when the map saw through it\n",
              behind_hidden, behind_seen);
  EXPECT_GT(behind_seen, 4 * behind_hidden);
  EXPECT_GT(behind_seen, 200u);
  EXPECT_GE(count(hidden, ChangeType::kRemoved, 3.5, 4.5), 100u);    // the solid screen was removed ...
  EXPECT_EQ(count(not_hidden, ChangeType::kRemoved, 3.5, 4.5), 0u);  // ... the seen-through one was never there
}

TEST(ChangeDetector, SurfaceTheMappingLogsOnlyGlimpsedIsNoRemovedRegion) {
  // The removed pole, with the map's evidence layer saying its logs hit the pole's cells in a few
  // frames only (fewer than cluster.removed_min_map_hits: a glimpse) or in enough.
  std::vector<Truth> truth;
  ChangedWorld(&truth);
  const Truth* pole = nullptr;
  for (const Truth& t : truth) pole = t.name == "removed_pole" ? &t : pole;
  ASSERT_NE(pole, nullptr);
  // The cells the mapping drive's points on the pole fell in (as WithHitEvidence, with `hits`).
  std::set<std::tuple<int, int, int>> pole_cells;
  for (const Scan& s : DriveOf(BaseWorld(), 1))
    for (const Vec3& p : s.points) {
      if (!((p.array() >= pole->lo.array() - 0.05).all() && (p.array() <= pole->hi.array() + 0.05).all())) continue;
      const VoxelKey k = KeyOfPoint(p, 0.5);
      pole_cells.insert({k.x(), k.y(), k.z()});
    }
  ASSERT_GE(pole_cells.size(), 5u);
  auto with_pole_hits = [&](uint32_t hits) {
    auto tiles = BaseMap();
    for (const auto& [x, y, z] : pole_cells)
      for (auto& [key, tile] : tiles) {
        if (tile.Owns(VoxelKey(x, y, z), 0.5)) {
          EXPECT_TRUE(tile.AddEvidence(VoxelKey(x, y, z), {hits, 0, 1}).ok());
        }
      }
    return tiles;
  };
  auto pole_region = [&](const ChangeMask& mask, const ClusterConfig& cluster) -> const ChangeRegion* {
    static thread_local std::vector<ChangeRegion> regions;
    regions = ClusterChanges(mask, cluster).value();
    for (const ChangeRegion& r : regions) {
      if (Matches(r, *pole) && r.type == ChangeType::kRemoved) return &r;
    }
    return nullptr;
  };
  ClusterConfig cluster = ShortDriveClusters();
  ASSERT_EQ(cluster.removed_min_map_hits, 4u);
  const ChangeMask no_evidence = RunChange(BaseMap(), ChangedDrive());
  const ChangeMask glimpsed = RunChange(with_pole_hits(3), ChangedDrive());
  const ChangeMask known = RunChange(with_pole_hits(4), ChangedDrive());
  ASSERT_NE(pole_region(no_evidence, cluster), nullptr);  // a map without evidence is not judged
  EXPECT_EQ(pole_region(no_evidence, cluster)->map_hits, 0u);
  EXPECT_EQ(pole_region(glimpsed, cluster), nullptr);
  ASSERT_NE(pole_region(known, cluster), nullptr);
  EXPECT_EQ(pole_region(known, cluster)->map_hits, 4u);
  EXPECT_EQ(pole_region(known, cluster)->num_cells(), pole_region(no_evidence, cluster)->num_cells());
  // The diagnostics name the rule.
  auto u = ExplainUnreported(glimpsed, ChangeConfig{}, cluster);
  ASSERT_TRUE(u.ok());
  bool named = false;
  for (const UnreportedCluster& c : *u) {
    for (const std::string& why : c.reasons) named = named || why == "cluster.removed_min_map_hits: 3 < 4";
  }
  EXPECT_TRUE(named);
  cluster.removed_min_map_hits = 0;
  EXPECT_NE(pole_region(glimpsed, cluster), nullptr);
}

TEST(ChangeDetector, MixedCellsTheMapSawAsSolidAreCrossedThroughItsEvidence) {
  // The moved parcel's old place: its corners and its foot share 1 m NDT voxels with the
  // pavement or with two faces, so their Gaussians are no thin plane and cannot be crossed. With
  // the map's evidence layer (hit in >= mixed_min_map_hits mapping frames, never seen through)
  // those cells are crossed cell by cell, and more of the removed parcel is reported.
  const auto base_scans = DriveOf(BaseWorld(), 1);
  const auto map = WithHitEvidence(BaseMap(), base_scans);
  std::vector<Truth> truth;
  ChangedWorld(&truth);
  const Truth* old_place = nullptr;
  for (const Truth& t : truth) old_place = t.name == "moved_parcel_old" ? &t : old_place;
  ASSERT_NE(old_place, nullptr);
  auto removed_in = [&](const ChangeMask& mask) {
    size_t n = 0;
    for (const ChangeCell& c : mask.Changes()) {
      const Vec3 centre = (c.key.cast<double>() + Vec3::Constant(0.5)) * mask.resolution();
      const bool inside = (centre.array() >= old_place->lo.array() - 0.25).all() &&
                          (centre.array() <= old_place->hi.array() + 0.25).all();
      n += inside && c.type == ChangeType::kRemoved;
    }
    return n;
  };
  const ChangeConfig cfg;  // the defaults: the rule on (mixed_min_map_hits 10)
  ChangeConfig off = cfg;
  off.mixed_min_map_hits = 0;
  const ChangeMask with_rule = RunChange(map, ChangedDrive(), cfg);
  const ChangeMask without = RunChange(map, ChangedDrive(), off);
  const ChangeMask no_evidence = RunChange(BaseMap(), ChangedDrive(), cfg);
  std::printf(
      "[mixed] removed cells at the parcel's old place: %zu with the rule, %zu without, %zu without "
      "the evidence layer\n",
      removed_in(with_rule), removed_in(without), removed_in(no_evidence));
  EXPECT_GT(removed_in(with_rule), removed_in(without));
  EXPECT_EQ(removed_in(without), removed_in(no_evidence));  // nothing else reads the hits here
  // The truths are still found, and nothing else appears.
  const auto regions = Regions(with_rule);
  PrintRegions("mixed", regions);
  for (const ChangeRegion& r : regions) {
    bool at_truth = false;
    for (const Truth& t : truth) at_truth = at_truth || Matches(r, t);
    EXPECT_TRUE(at_truth) << "region at no true change, centroid " << r.centroid.transpose();
  }
  // A map that saw those cells through now and then (an edge that mapping rays graze) does not
  // qualify: misses above mixed_max_map_miss_ratio of the cell's observations, yet below the
  // share at which the prior rule (removed_max_prior_miss_ratio) acts on its own.
  auto grazed_by = [&](double share) {
    auto g = map;
    for (auto& [key, tile] : g) {
      for (const KeyedEvidence& e : tile.SortedEvidence()) {
        if (e.cell.hits < cfg.mixed_min_map_hits) continue;
        const auto misses = static_cast<uint32_t>(std::ceil(share * e.cell.hits / (1.0 - share)));
        EXPECT_TRUE(tile.AddEvidence(e.key, {0, misses, 0}).ok());
      }
    }
    return g;
  };
  ASSERT_LT(cfg.mixed_max_map_miss_ratio + 0.05, cfg.removed_max_prior_miss_ratio);
  EXPECT_EQ(removed_in(RunChange(grazed_by(cfg.mixed_max_map_miss_ratio + 0.05), ChangedDrive(), cfg)),
            removed_in(without));
  // A rare miss (under the ratio) still qualifies.
  EXPECT_EQ(removed_in(RunChange(grazed_by(cfg.mixed_max_map_miss_ratio / 3), ChangedDrive(), cfg)),
            removed_in(with_rule));
  // Only ray segments that start within mixed_max_range of the sensor cross mixed cells (the
  // parcel is 5–15 m from the sensor).
  ChangeConfig near_only = cfg;
  near_only.mixed_max_range_m = 2.0;
  EXPECT_EQ(removed_in(RunChange(map, ChangedDrive(), near_only)), removed_in(without));
  // An unchanged drive against the evidence map: still no regions.
  EXPECT_TRUE(Regions(RunChange(map, DriveOf(BaseWorld(), 3), cfg)).empty());
}

TEST(ChangeDetector, AWallOnACellBoundaryInsideItsNdtVoxelIsRemovedFromBothCells) {
  // A wall whose street face lies on y = 6.5: inside one 1 m NDT voxel (y 6–7), on the boundary
  // of its two evidence cells. With 2 cm range noise the map holds the face in both cells, under
  // one Gaussian. Removed, rays change side of that plane in one of the two cells; they still pass
  // through its core in the other, so both are reported (not half the face).
  Scene base = BaseWorld();
  base.boxes.push_back({Vec3(1, 6.5, 0), Vec3(12, 7.1, 3), Vec3::Zero(), false, "wall"});
  Scene changed = base;
  changed.boxes.pop_back();
  const auto map = BuildMap(DriveOf(base, 1));
  const ChangeMask mask = RunChange(map, DriveOf(changed, 2));
  size_t row[2] = {0, 0};  // removed cells of the face: y in [6.0, 6.5) and [6.5, 7.0)
  size_t face_cells[2] = {0, 0};
  for (const ChangeCell& c : mask.cells()) {
    const Vec3 centre = (c.key.cast<double>() + Vec3::Constant(0.5)) * mask.resolution();
    if (centre.x() < 2.0 || centre.x() > 11.0 || centre.z() < 0.5 || centre.z() > 2.5) continue;
    const int r = c.key.y() == 12 ? 0 : c.key.y() == 13 ? 1 : -1;
    if (r < 0 || !c.map_surface) continue;
    ++face_cells[r];
    row[r] += c.type == ChangeType::kRemoved;
  }
  std::printf("[boundary] removed cells: %zu of %zu in front of y = 6.5, %zu of %zu behind\n", row[0], face_cells[0],
              row[1], face_cells[1]);
  ASSERT_GT(face_cells[0], 20u);
  ASSERT_GT(face_cells[1], 20u);
  EXPECT_GE(row[0] * 10, face_cells[0] * 9);  // without the core rule: 43 of 45 and 30 of 41
  EXPECT_GE(row[1] * 10, face_cells[1] * 9);
}

TEST(ChangeDetector, TheEvidenceLayerExplainsPointsTheCoarseGaussiansMiss) {
  // A 1 m Gaussian of a mixed voxel (a box's edge and the pavement) does not reach every point
  // of its surfaces. Where the map's evidence layer saw surface in that very cell, a drive's
  // points there are no new surface. With a strict explain_sigma an unchanged drive shows
  // "changed" cells against the Gaussians alone, and none where the evidence layer knows them.
  ChangeConfig strict;
  strict.explain_sigma = 1.0;
  strict.min_explained_ratio = 0.0;  // the frames stay in: only the cells are compared
  const auto drive = DriveOf(BaseWorld(), 3);
  auto changed_cells = [](const ChangeMask& m) {
    size_t n = 0;
    for (const ChangeCell& c : m.Changes()) n += c.type == ChangeType::kChanged;
    return n;
  };
  const size_t gaussians_only = changed_cells(RunChange(BaseMap(), drive, strict));
  const auto with_evidence = WithHitEvidence(BaseMap(), DriveOf(BaseWorld(), 1));
  const size_t evidence = changed_cells(RunChange(with_evidence, drive, strict));
  std::printf(
      "[evidence] changed cells of an unchanged drive (explain_sigma 1): %zu against the Gaussians, %zu "
      "with the evidence layer\n",
      gaussians_only, evidence);
  EXPECT_GT(gaussians_only, 20u);
  EXPECT_LE(evidence * 10, gaussians_only);
}

TEST(ChangeDetector, TurnedPanelIsChanged) {
  // A sign panel turned by 40 degrees about its vertical axis: same place, other orientation.
  Scene base = BaseWorld(), turned = BaseWorld();
  base.panels.push_back({Vec3(-2, 5.5, 1.25), 0.0, 2.0, 1.5, "panel"});
  turned.panels.push_back({Vec3(-2, 5.5, 1.25), 40.0 * M_PI / 180.0, 2.0, 1.5, "panel"});
  const auto tiles = BuildMap(DriveOf(base, 1));
  const ChangeMask mask = RunChange(tiles, DriveOf(turned, 2));
  const auto regions = Regions(mask);
  PrintRegions("turned", regions);
  const Truth truth{"panel", ChangeType::kChanged, Vec3(-3, 4.8, 0.5), Vec3(-1, 6.2, 2.0)};
  ASSERT_EQ(regions.size(), 1u);
  EXPECT_TRUE(Matches(regions[0], truth));
  EXPECT_EQ(regions[0].type, ChangeType::kChanged);
  EXPECT_GT(regions[0].cells_changed, 0u);
}

TEST(ChangeDetector, UnchangedSceneWithRangeNoiseGivesNoRegions) {
  // Same world, another drive: 2 cm Gaussian range noise, different samples.
  const auto scans = DriveOf(BaseWorld(), 3);
  const ChangeMask mask = RunChange(BaseMap(), scans);
  const auto regions = Regions(mask);
  std::printf("[noise] observed cells=%zu changed cells=%zu regions=%zu\n", mask.stats().observed_cells,
              mask.Changes().size(), regions.size());
  PrintRegions("noise", regions);
  EXPECT_TRUE(regions.empty());
  EXPECT_LT(mask.Changes().size(), mask.stats().observed_cells / 1000 + 3);
}

TEST(ChangeDetector, BadlyRegisteredFramesContributeNoEvidence) {
  const auto& scans = ChangedDrive();
  // Degenerate frames, frames with a large covariance, frames that did not converge.
  FrameQuality degenerate = GoodQuality();
  degenerate.degenerate = true;
  FrameQuality uncertain = GoodQuality();
  uncertain.covariance(0, 0) = 0.3 * 0.3;
  FrameQuality spinning = GoodQuality();
  spinning.covariance(5, 5) = 0.02 * 0.02;
  FrameQuality diverged = GoodQuality();
  diverged.converged = false;
  const std::pair<FrameQuality, FrameGate> cases[] = {{degenerate, FrameGate::kDegenerate},
                                                      {uncertain, FrameGate::kPositionUncertain},
                                                      {spinning, FrameGate::kRotationUncertain},
                                                      {diverged, FrameGate::kNotConverged}};
  for (const auto& [q, gate] : cases) {
    ChangeAccumulator acc = NewAccumulator(BaseMap());
    for (const Scan& s : scans) {
      auto st = acc.AddFrame(s.points, s.origin, 1, q);
      ASSERT_TRUE(st.ok());
      EXPECT_EQ(st->gate, gate);
    }
    const ChangeMask mask = acc.Finish();
    EXPECT_EQ(mask.stats().frames_by_gate[static_cast<int>(gate)], scans.size());
    EXPECT_EQ(mask.stats().observed_cells, 0u) << FrameGateName(gate);
    EXPECT_TRUE(Regions(mask).empty());
  }
  // Misregistered frames that claim a good registration: the map disagrees with them everywhere.
  ChangeAccumulator acc = NewAccumulator(BaseMap());
  const Pose wrong = PoseFromXyzRpy(0.6, -0.4, 0.2, 0.0, 0.0, 0.04);
  size_t inconsistent = 0;
  double ratio_sum = 0;
  for (const Scan& s : scans) {
    auto st = acc.AddFrame(Transformed(wrong, s.points), wrong * s.origin, 1, GoodQuality());
    ASSERT_TRUE(st.ok());
    inconsistent += st->gate == FrameGate::kInconsistent;
    ratio_sum += st->explained_ratio;
  }
  std::printf("[gating] misregistered frames (0.6 m, 2.3 deg): %zu of %zu gated inconsistent, mean explained %.2f\n",
              inconsistent, scans.size(), ratio_sum / scans.size());
  EXPECT_EQ(inconsistent, scans.size());
  EXPECT_TRUE(Regions(acc.Finish()).empty());
}

TEST(ChangeDetector, DegenerateNdtAlignmentIsGated) {
  // A real NDT alignment in a straight corridor is degenerate along it: no change evidence.
  const Points corridor = testing::CorridorScene(4);
  auto map = NdtMap::Build(corridor, {});
  ASSERT_TRUE(map.ok());
  const Points scan = testing::CorridorScene(5);
  auto a = Align(*map, scan, PoseFromXyzRpy(0.3, 0.1, 0, 0, 0, 0.01));
  ASSERT_TRUE(a.ok());
  EXPECT_TRUE(a->degenerate);
  std::map<TileKey, Tile> tiles;
  InsertIntoTiles(corridor, "base", TileConfig{}, &tiles);
  ChangeAccumulator acc = NewAccumulator(tiles);
  auto st = acc.AddFrame(Transformed(a->transform, scan), a->transform.translation() + Vec3(0, 0, 1.5), 1,
                         FrameQualityFromAlignment(*a));
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->gate, FrameGate::kDegenerate);
  EXPECT_EQ(acc.Finish().stats().observed_cells, 0u);
}

TEST(ChangeDetector, IdenticalForAnyThreadCount) {
  std::vector<Scan> scans(ChangedDrive().begin(), ChangedDrive().begin() + 10);
  std::vector<std::vector<ChangeCell>> cells;
  for (int threads : {1, 2, 4}) {
    ChangeConfig c;
    c.num_threads = threads;
    cells.push_back(RunChange(BaseMap(), scans, c).cells());
  }
  ASSERT_FALSE(cells[0].empty());
  for (size_t r = 1; r < cells.size(); ++r) {
    ASSERT_EQ(cells[r].size(), cells[0].size());
    for (size_t i = 0; i < cells[0].size(); ++i) {
      const auto &a = cells[0][i], &b = cells[r][i];
      ASSERT_TRUE(a.key == b.key && a.type == b.type && a.hit_frames == b.hit_frames &&
                  a.unexplained_frames == b.unexplained_frames && a.crossed_frames == b.crossed_frames &&
                  a.confidence == b.confidence);
    }
  }
}

TEST(ChangeDetector, FullChainIgnoresTrafficAndFindsTheRemovedPole) {
  // The changed world with traffic: dynamic removal (three phases), then change detection.
  Scene world = ChangedWorld(nullptr);
  world.boxes.push_back({Vec3(-34, 2.1, 0.2), Vec3(-29.5, 3.9, 1.5), Vec3(13.5, 0, 0), true, "overtaking_car"});
  world.boxes.push_back({Vec3(40, -3.9, 0.2), Vec3(44.5, -2.1, 1.5), Vec3(-11, 0, 0), true, "oncoming_car"});
  world.boxes.push_back({Vec3(-3, -7.5, 0), Vec3(-2.4, -6.9, 1.8), Vec3(0, 1.6, 0), true, "pedestrian"});
  const auto scans = DriveOf(world, 4);
  auto dyn = std::move(DynamicAccumulator::Create({})).value();
  for (const Scan& s : scans) ASSERT_TRUE(dyn.AddSurfaceScan(s.points, s.origin).ok());
  for (const Scan& s : scans) ASSERT_TRUE(dyn.AddRayScan(s.points, s.origin, 0).ok());
  const DynamicMap dynamic = dyn.Classify();
  ChangeAccumulator acc = NewAccumulator(BaseMap());
  ASSERT_TRUE(acc.SeedCells(dynamic.StaticVoxelCentres()).ok());
  size_t removed = 0, actor_points = 0, actor_removed = 0;
  int64_t stamp = 0;
  for (const Scan& s : scans) {
    Points gone;
    const Points kept = dynamic.RemoveDynamic(s.points, &gone);
    removed += gone.size();
    const auto mask = dynamic.DynamicMask(s.points);
    for (size_t i = 0; i < s.points.size(); ++i) {
      actor_points += s.dynamic[i];
      actor_removed += s.dynamic[i] && mask[i];
    }
    ASSERT_TRUE(acc.AddFrame(kept, s.origin, stamp += 100'000'000, GoodQuality()).ok());
  }
  const auto regions = Regions(acc.Finish());
  PrintRegions("chain", regions);
  std::printf("[chain] dynamic points removed=%zu (actors: %zu of %zu) regions=%zu\n", removed, actor_removed,
              actor_points, regions.size());
  std::vector<Truth> truth;
  ChangedWorld(&truth);
  for (const auto& r : regions) {
    bool any = false;
    for (const Truth& t : truth) any = any || Matches(r, t);
    EXPECT_TRUE(any) << "false region at " << r.centroid.transpose();
  }
  bool pole = false;
  for (const auto& r : regions) pole = pole || (Matches(r, truth[0]) && r.type == ChangeType::kRemoved);
  EXPECT_TRUE(pole);
}

TEST(ChangeDetector, FrameLooksWeighTheTravelEachFrameStandsFor) {
  ChangeConfig cfg;
  EXPECT_EQ(FrameLooks({}, cfg).size(), 0u);
  EXPECT_EQ(FrameLooks({Vec3(1, 2, 3)}, cfg), std::vector<double>{1.0});
  // 0, 1, 3, 3, 23 m along x: ends weigh the way to their neighbour; a standstill the floor; a
  // 20 m gap the cap.
  const auto w = FrameLooks({Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(3, 0, 0), Vec3(3, 0, 0), Vec3(23, 0, 0)}, cfg);
  ASSERT_EQ(w.size(), 5u);
  EXPECT_DOUBLE_EQ(w[0], 1.0);
  EXPECT_DOUBLE_EQ(w[1], 1.5);
  EXPECT_DOUBLE_EQ(w[2], 1.0);
  EXPECT_DOUBLE_EQ(w[3], cfg.max_looks_per_frame);  // halfway to 23 m: 10 m, at the cap
  EXPECT_DOUBLE_EQ(w[4], cfg.max_looks_per_frame);
  cfg.look_spacing_m = 2.0;
  EXPECT_DOUBLE_EQ(FrameLooks({Vec3(0, 0, 0), Vec3(0, 1, 0)}, cfg)[0], 0.5);
  const auto still = FrameLooks({Vec3(5, 5, 0), Vec3(5, 5, 0), Vec3(5, 5, 0)}, cfg);
  for (double x : still) EXPECT_DOUBLE_EQ(x, cfg.min_looks_per_frame);
}

// The same changed street driven as a dense log (0.5 m between frames, 10 Hz at 5 m/s) and as
// keyframes every 6 m: weighted by their looks, both give the same regions with the default
// support thresholds; counted in frames (every frame one look), the keyframes find nothing.
TEST(ChangeDetector, KeyframesFindTheChangesOfTheDenseLogWhenWeighedInLooks) {
  std::vector<Truth> truth;
  const Scene world = ChangedWorld(&truth);
  const auto dense = testing::Drive(world, Lidar(), kStart, kEnd, 73, 10.0, 7);  // 0.5 m apart
  std::vector<Scan> keyframes;
  for (size_t i = 0; i < dense.size(); i += 12) keyframes.push_back(dense[i]);  // 6 m apart
  ASSERT_EQ(keyframes.size(), 7u);
  auto run = [&](const std::vector<Scan>& scans, bool weigh) {
    std::vector<Vec3> origins;
    for (const Scan& s : scans) origins.push_back(s.origin);
    const std::vector<double> looks = FrameLooks(origins, ChangeConfig{});
    ChangeAccumulator acc = NewAccumulator(BaseMap());
    int64_t stamp = 1'000'000'000;
    for (size_t i = 0; i < scans.size(); ++i) {
      EXPECT_TRUE(acc.AddFrame(scans[i].points, scans[i].origin, stamp += 100'000'000, GoodQuality(), nullptr,
                               weigh ? looks[i] : 1.0)
                      .ok());
    }
    auto r = ClusterChanges(acc.Finish());  // default thresholds: 20 looks per region
    EXPECT_TRUE(r.ok());
    return r.ok() ? *r : std::vector<ChangeRegion>{};
  };
  auto found = [&](const std::vector<ChangeRegion>& regions) {
    size_t n = 0;
    for (const Truth& t : truth) {
      bool hit = false;
      for (const auto& r : regions)
        hit = hit || (Matches(r, t) && (r.type == t.type || r.type == ChangeType::kChanged));
      n += hit;
    }
    for (const auto& r : regions) {
      bool any = false;
      for (const Truth& t : truth) any = any || Matches(r, t);
      EXPECT_TRUE(any) << "false region at " << r.centroid.transpose();
    }
    return n;
  };
  const auto dense_regions = run(dense, true);
  const auto key_regions = run(keyframes, true);
  const auto key_in_frames = run(keyframes, false);
  PrintRegions("dense", dense_regions);
  PrintRegions("keyframes", key_regions);
  std::printf("[looks] truths=%zu found: dense %zu, keyframes in looks %zu, keyframes in frames %zu\n", truth.size(),
              found(dense_regions), found(key_regions), found(key_in_frames));
  EXPECT_EQ(found(dense_regions), truth.size());
  EXPECT_EQ(found(key_regions), truth.size());
  EXPECT_EQ(found(key_in_frames), 0u);
}

TEST(ChangeDetector, KeyframeCellsSeenFromOneFrameJoinTheChangeTheyTouch) {
  // Keyframes 6 m apart: an object's edge is seen by one keyframe, with the looks of a change
  // (6 looks >= 3) but not from min_support_frames (2) frames. Such cells join a change of their
  // kind that they touch, and only those.
  const Scene world = ChangedWorld(nullptr);
  const auto dense = testing::Drive(world, Lidar(), kStart, kEnd, 73, 10.0, 7);
  std::vector<Scan> keyframes;
  std::vector<Vec3> origins;
  for (size_t i = 0; i < dense.size(); i += 12) keyframes.push_back(dense[i]), origins.push_back(dense[i].origin);
  auto run = [&](bool join) {
    ChangeConfig cfg;
    cfg.few_frames_join = join;
    const std::vector<double> looks = FrameLooks(origins, cfg);
    ChangeAccumulator acc = NewAccumulator(BaseMap(), cfg);
    int64_t stamp = 1'000'000'000;
    for (size_t i = 0; i < keyframes.size(); ++i) {
      EXPECT_TRUE(
          acc.AddFrame(keyframes[i].points, keyframes[i].origin, stamp += 100'000'000, GoodQuality(), nullptr, looks[i])
              .ok());
    }
    return acc.Finish();
  };
  const ChangeMask with = run(true), without = run(false);
  size_t joined = 0;
  for (const ChangeCell& c : with.Changes()) {
    if (!c.joined) {
      const ChangeCell* before = without.Find(c.key);
      ASSERT_NE(before, nullptr);
      EXPECT_EQ(before->type, c.type);  // the other changes are untouched
      continue;
    }
    ++joined;
    EXPECT_LT(c.support, ChangeConfig{}.min_support_frames);
    EXPECT_GE(c.support_looks, ChangeConfig{}.min_support_looks);
    bool touches = false;
    for (const ChangeCell& o : with.Changes()) {
      const bool kin = c.type == ChangeType::kRemoved ? o.type == ChangeType::kRemoved : o.type != ChangeType::kRemoved;
      touches = touches || (!o.joined && kin && (o.key - c.key).cwiseAbs().maxCoeff() == 1);
    }
    EXPECT_TRUE(touches) << c.key.transpose();
  }
  std::printf("[joined] changed cells: %zu with few_frames_join (%zu joined), %zu without\n", with.Changes().size(),
              joined, without.Changes().size());
  EXPECT_GT(joined, 0u);
  EXPECT_GT(with.Changes().size(), without.Changes().size());
  for (const ChangeCell& c : without.Changes()) {  // every change stays one (grown cells may be joined now)
    EXPECT_FALSE(c.joined);
    const ChangeCell* now = with.Find(c.key);
    ASSERT_NE(now, nullptr);
    EXPECT_EQ(now->type, c.type);
  }
}

TEST(ChangeDetector, RejectsBadInput) {
  ChangeConfig bad;
  bad.resolution_m = 0;
  EXPECT_EQ(ChangeAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
  bad = {};
  bad.removed_min_ratio = 2;
  EXPECT_EQ(ChangeAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
  auto acc = std::move(ChangeAccumulator::Create({})).value();
  EXPECT_EQ(acc.AddFrame({Vec3(1, 2, 3)}, Vec3::Zero(), 0, GoodQuality()).status().code(),
            StatusCode::kFailedPrecondition);
  TileConfig coarse;
  coarse.evidence_resolution = 1.0;
  EXPECT_EQ(acc.AddMapTile(Tile({0, 0}, coarse)).code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(acc.AddMapTile(Tile({0, 0}, TileConfig{})).ok());
  EXPECT_EQ(acc.AddMapTile(Tile({0, 0}, TileConfig{})).code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(acc.AddFrame({Vec3(1, 2, 3)}, Vec3(NAN, 0, 0), 0, GoodQuality()).status().code(),
            StatusCode::kInvalidArgument);
  // An empty tile is a map that has nothing there: new surface is new coverage, not "added".
  auto st = acc.AddFrame({Vec3(5, 5, 1), Vec3(5, 5, 1.1)}, Vec3(1, 1, 1), 0, GoodQuality());
  ASSERT_TRUE(st.ok());
  EXPECT_EQ(st->unexplained, 0u);
  EXPECT_FALSE(ClusterChanges(acc.Finish(), ClusterConfig{.connectivity = 5}).ok());
}

}  // namespace
}  // namespace hdmap::core
