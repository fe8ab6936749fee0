#include <gtest/gtest.h>

#include <algorithm>
#include <random>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "testing/scenes.hpp"

namespace hdmap::core {
namespace {

TEST(TileGrid, KeysNeighboursAndBoxes) {
  TileGrid g(64.0);
  EXPECT_EQ(g.KeyOf(0.0, 0.0), (TileKey{0, 0}));
  EXPECT_EQ(g.KeyOf(63.999, 64.0), (TileKey{0, 1}));
  EXPECT_EQ(g.KeyOf(-0.001, -64.0), (TileKey{-1, -1}));
  EXPECT_EQ(g.KeyOf(700000.0, 5000000.0), (TileKey{10937, 78125}));
  EXPECT_EQ(g.Origin({-2, 3}), Vec3(-128, 192, 0));
  const auto n = g.Neighbors({0, 0});
  ASSERT_EQ(n.size(), 8u);
  EXPECT_TRUE(std::is_sorted(n.begin(), n.end()));
  EXPECT_EQ(g.Neighbors({5, 5}, 2).size(), 24u);
  const auto box = g.KeysInBox(-1, -1, 65, 10);
  EXPECT_EQ(box.size(), 6u);  // ix -1..1, iy -1..0
  EXPECT_TRUE(g.KeysInBox(10, 10, 0, 0).empty());
}

TEST(TileConfig, ResolutionsMustDivideTheTile) {
  TileConfig c;
  EXPECT_TRUE(c.Validate().ok());
  c.ndt_resolutions = {3.0};
  EXPECT_EQ(c.Validate().code(), StatusCode::kInvalidArgument);
  c.ndt_resolutions = {};
  EXPECT_FALSE(c.Validate().ok());
  c = {};
  c.evidence_resolution = -1;
  EXPECT_FALSE(c.Validate().ok());
}

Points RandomPoints(unsigned seed, size_t n, const Vec3& origin, double extent) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, extent);
  Points p;
  for (size_t i = 0; i < n; ++i) p.push_back(origin + Vec3(u(rng), u(rng), 0.2 * u(rng)));
  return p;
}

TEST(Tile, InsertPointsFillsEveryLayerAndSkipsForeignPoints) {
  Tile t({0, 0}, {});
  Points pts = RandomPoints(1, 5000, Vec3(0, 0, 0), 63.9);
  pts.push_back(Vec3(70, 1, 1));                                        // tile (1, 0)
  pts.push_back(Vec3(std::numeric_limits<double>::quiet_NaN(), 1, 1));  // not finite
  EXPECT_EQ(t.InsertPoints(pts, "job-1"), 2u);
  EXPECT_EQ(t.provenance().at("job-1"), 5000u);
  uint64_t total = 0;
  for (const auto& c : t.SortedCells(1)) total += c.stats.count;
  EXPECT_EQ(total, 5000u);
  EXPECT_GT(t.NumCells(1), t.NumCells(0));  // 1 m layer has more voxels than the 2 m layer
  // A voxel's statistics match a direct computation.
  const auto cells = t.SortedCells(0);
  const auto& c = cells.front();
  const Vec3 centre = (c.key.cast<double>() + Vec3::Constant(0.5)) * 2.0;
  Vec3 sum = Vec3::Zero();
  uint64_t n = 0;
  for (size_t i = 0; i < 5000; ++i) {
    const Vec3 r = pts[i] / 2.0;
    if (VoxelKey(int(std::floor(r.x())), int(std::floor(r.y())), int(std::floor(r.z()))) == c.key) {
      sum += pts[i] - centre;
      ++n;
    }
  }
  EXPECT_EQ(c.stats.count, n);
  EXPECT_LT((c.stats.Sum() - sum).norm(), 1e-9);
}

void ExpectSameWithin(const Tile& a, const Tile& b, double tol) {
  ASSERT_EQ(a.provenance(), b.provenance());
  for (size_t li = 0; li < a.num_layers(); ++li) {
    const auto x = a.SortedCells(li), y = b.SortedCells(li);
    ASSERT_EQ(x.size(), y.size());
    for (size_t i = 0; i < x.size(); ++i) {
      ASSERT_EQ(x[i].key, y[i].key);
      ASSERT_EQ(x[i].stats.count, y[i].stats.count);  // counts: bit for bit
      for (int k = 0; k < 3; ++k) EXPECT_NEAR(x[i].stats.sum[k], y[i].stats.sum[k], tol);
      for (int k = 0; k < 6; ++k) EXPECT_NEAR(x[i].stats.sum_sq[k], y[i].stats.sum_sq[k], tol);
    }
  }
  const auto ex = a.SortedEvidence(), ey = b.SortedEvidence();
  ASSERT_EQ(ex.size(), ey.size());
  for (size_t i = 0; i < ex.size(); ++i) {
    EXPECT_EQ(ex[i].key, ey[i].key);
    EXPECT_TRUE(ex[i].cell == ey[i].cell);
  }
}

void MergePropertyAt(const Vec3& origin) {
  const TileGrid g(64.0);
  const TileKey key = g.KeyOf(origin);
  const Vec3 corner = g.Origin(key) + Vec3(0, 0, origin.z());
  // Six deltas (six "jobs") of random points and evidence in one tile.
  std::vector<Tile> deltas;
  std::mt19937 rng(9);
  for (int j = 0; j < 6; ++j) {
    Tile d(key, {});
    d.InsertPoints(RandomPoints(100 + j, 3000, corner, 63.9), "job-" + std::to_string(j % 4));
    std::uniform_int_distribution<int> ui(0, 127);
    for (int e = 0; e < 500; ++e) {
      const VoxelKey k(static_cast<int>(std::floor(corner.x() / 0.5)) + ui(rng),
                       static_cast<int>(std::floor(corner.y() / 0.5)) + ui(rng), ui(rng) % 8);
      EXPECT_TRUE(d.AddEvidence(k, {static_cast<uint32_t>(ui(rng)), static_cast<uint32_t>(ui(rng)),
                                    static_cast<int64_t>(1'700'000'000'000'000'000LL + ui(rng))})
                      .ok());
    }
    deltas.push_back(std::move(d));
  }
  Tile reference(key, {});
  for (const auto& d : deltas) ASSERT_TRUE(reference.Merge(d).ok());
  // Any order, and any grouping ((a+b)+(c+d)...), gives the same tile.
  std::vector<int> order = {0, 1, 2, 3, 4, 5};
  for (int trial = 0; trial < 5; ++trial) {
    std::shuffle(order.begin(), order.end(), rng);
    Tile left(key, {}), right(key, {});
    for (int i = 0; i < 3; ++i) ASSERT_TRUE(left.Merge(deltas[order[i]]).ok());
    for (int i = 3; i < 6; ++i) ASSERT_TRUE(right.Merge(deltas[order[i]]).ok());
    ASSERT_TRUE(right.Merge(left).ok());
    ExpectSameWithin(reference, right, 1e-9);
  }
}

TEST(Tile, MergeIsAssociativeAndCommutative) { MergePropertyAt(Vec3(10, 10, 0)); }
TEST(Tile, MergeIsAssociativeAndCommutativeAtUtmScale) { MergePropertyAt(Vec3(712300.0, 5012300.0, 250.0)); }

// The bulk path adds exactly what adding cell by cell does, and nothing when a key is foreign.
TEST(Tile, BulkAddStatsEqualsOneByOneAndIsAllOrNothing) {
  Tile src({0, 0}, {});
  src.InsertPoints(testing::StreetScene(1, 0.3), "job");
  Tile one(src.key(), src.config()), bulk(src.key(), src.config());
  for (size_t li = 0; li < src.num_layers(); ++li) {
    const auto cells = src.SortedCells(li);
    ASSERT_GT(cells.size(), 10u);
    for (const auto& c : cells) ASSERT_TRUE(one.AddStats(li, c.key, c.stats).ok());
    ASSERT_TRUE(bulk.AddStats(li, cells).ok());
    ASSERT_TRUE(bulk.AddStats(li, cells).ok());  // twice: statistics add up
    for (const auto& c : cells) ASSERT_TRUE(one.AddStats(li, c.key, c.stats).ok());
  }
  EXPECT_TRUE(bulk.Equals(one));
  auto bad = src.SortedCells(1);
  bad.push_back({VoxelKey(1000, 0, 0), bad.front().stats});  // outside tile (0, 0)
  const Tile before = bulk;
  EXPECT_EQ(bulk.AddStats(1, bad).code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(bulk.Equals(before));
  EXPECT_EQ(bulk.AddStats(7, bad).code(), StatusCode::kInvalidArgument);
}

TEST(Tile, SubtractUndoesAMergeAndRefusesToGoNegative) {
  Tile base({0, 0}, {}), drive({0, 0}, {});
  base.InsertPoints(RandomPoints(1, 4000, Vec3::Zero(), 63), "base");
  drive.InsertPoints(RandomPoints(2, 2000, Vec3::Zero(), 63), "drive-7");
  ASSERT_TRUE(drive.AddEvidence(VoxelKey(3, 3, 1), {5, 2, 100}).ok());
  Tile merged = base;
  ASSERT_TRUE(merged.Merge(drive).ok());
  EXPECT_EQ(merged.provenance().at("drive-7"), 2000u);
  Tile reverted = merged;
  ASSERT_TRUE(reverted.Subtract(drive).ok());
  EXPECT_EQ(reverted.provenance().count("drive-7"), 0u);
  for (size_t li = 0; li < 2; ++li) {
    const auto a = reverted.SortedCells(li), b = base.SortedCells(li);
    ASSERT_EQ(a.size(), b.size());
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_EQ(a[i].stats.count, b[i].stats.count);
      for (int k = 0; k < 6; ++k) EXPECT_NEAR(a[i].stats.sum_sq[k], b[i].stats.sum_sq[k], 1e-9);
    }
  }
  // Subtracting twice would go negative: refused, and nothing changes.
  const Tile before = reverted;
  EXPECT_EQ(reverted.Subtract(drive).code(), StatusCode::kFailedPrecondition);
  EXPECT_TRUE(reverted.Equals(before));
  // Different keys or configs do not mix.
  EXPECT_EQ(base.Merge(Tile({1, 0}, {})).code(), StatusCode::kFailedPrecondition);
  TileConfig other;
  other.ndt_resolutions = {1.0};
  EXPECT_EQ(base.Merge(Tile({0, 0}, other)).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(base.AddEvidence(VoxelKey(1000, 0, 0), {1, 0, 0}).code(), StatusCode::kInvalidArgument);
}

TEST(Tile, NdtMapFromTilesRegistersAScan) {
  std::map<TileKey, Tile> tiles;
  Points world = testing::StreetScene(1);
  for (auto& p : world) p += Vec3(60, 40, 0);  // spans two tiles
  InsertIntoTiles(VoxelDownsample(world, 0.1), "base", {}, &tiles);
  ASSERT_GE(tiles.size(), 2u);
  std::vector<const Tile*> ptrs;
  for (const auto& [k, t] : tiles) ptrs.push_back(&t);
  auto map = NdtMapFromTiles(ptrs, 1);
  ASSERT_TRUE(map.ok()) << map.status().ToString();
  const Pose T_true = Pose(Eigen::Translation3d(60, 40, 0)) * PoseFromXyzRpy(0.3, -0.2, 0.05, 0.005, -0.005, 0.01);
  Points src = VoxelDownsample(Transformed(T_true.inverse(),
                                           [] {
                                             Points w = testing::StreetScene(2);
                                             for (auto& p : w) p += Vec3(60, 40, 0);
                                             return w;
                                           }()),
                               0.2);
  auto a = Align(*map, src, Pose(Eigen::Translation3d(60, 40, 0)));
  ASSERT_TRUE(a.ok());
  EXPECT_LT((a->transform.translation() - T_true.translation()).norm(), 0.01);
}

}  // namespace
}  // namespace hdmap::core
