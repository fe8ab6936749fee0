// core/tile/tile_cells.hpp: the NDT voxels of evidence cells, taking cells out of a tile,
// merging keyed tiles, undoing one version's contribution.
#include <gtest/gtest.h>

#include "hdmap/core/tile/tile_cells.hpp"

namespace hdmap::core {
namespace {

TileConfig Config() { return TileConfig{}; }  // 64 m tiles, layers 2 m and 1 m, evidence 0.5 m

TEST(TileCells, NdtKeysOfCellsAreTheLayerVoxelsHoldingTheCellCentres) {
  const std::vector<VoxelKey> cells = {VoxelKey(0, 0, 0), VoxelKey(1, 1, 1), VoxelKey(2, 0, 0), VoxelKey(-1, 0, 0)};
  const auto keys = NdtKeysOfCells(cells, 0.5, {2.0, 1.0});
  ASSERT_EQ(keys.size(), 2u);
  // 2 m layer: centres 0.25, 0.75, 1.25 and -0.25 → voxels 0 and -1 on x.
  EXPECT_EQ(keys[0].size(), 2u);
  EXPECT_TRUE(keys[0].count(VoxelKey(0, 0, 0)));
  EXPECT_TRUE(keys[0].count(VoxelKey(-1, 0, 0)));
  // 1 m layer: x voxels 0, 0, 1, -1 and (1,1,1)'s centre 0.75 → (0,0,0).
  EXPECT_EQ(keys[1].size(), 3u);
  EXPECT_TRUE(keys[1].count(VoxelKey(1, 0, 0)));
}

TEST(TileCells, TakeCellsMovesExactlyTheListedVoxels) {
  Tile t(TileKey{0, 0}, Config());
  const Points pts = {Vec3(0.5, 0.5, 0.5), Vec3(0.6, 0.4, 0.5), Vec3(10.5, 10.5, 1.5), Vec3(10.2, 10.7, 1.2)};
  ASSERT_EQ(t.InsertPoints(pts, "job-1"), 0u);  // none skipped
  const Tile before = t;
  const auto keys = NdtKeysOfCells({VoxelKey(1, 1, 1)}, 0.5, Config().ndt_resolutions);  // the first two points
  std::optional<Tile> taken;
  auto moved = TakeCells(&t, keys, &taken);
  ASSERT_TRUE(moved.ok()) << moved.status().ToString();
  EXPECT_TRUE(*moved);
  ASSERT_TRUE(taken.has_value());
  for (size_t l = 0; l < 2; ++l) {
    EXPECT_EQ(taken->NumCells(l), 1u) << l;
    EXPECT_EQ(t.NumCells(l), 1u) << l;
    EXPECT_EQ(taken->SortedCells(l)[0].stats.count, 2u);
  }
  // Taken + rest = the tile before (statistics exact; provenance stays with the tile).
  Tile sum = t;
  ASSERT_TRUE(sum.Merge(*taken).ok());
  for (size_t l = 0; l < 2; ++l) EXPECT_EQ(sum.SortedCells(l).size(), before.SortedCells(l).size());
  // Nothing left there: nothing moves.
  std::optional<Tile> none;
  EXPECT_FALSE(*TakeCells(&t, keys, &none));
  EXPECT_FALSE(none.has_value());
}

TEST(TileCells, WithoutContributionUndoesOneVersionAndRefusesWhatALaterOneRemoved) {
  const TileConfig tc = Config();
  Tile v1(TileKey{0, 0}, tc), v2(TileKey{0, 0}, tc), later(TileKey{0, 0}, tc);
  v1.InsertPoints({Vec3(1.2, 1.2, 1.2), Vec3(5.5, 5.5, 1.0)}, "base");
  v2 = v1;
  v2.InsertPoints({Vec3(20.5, 20.5, 1.0), Vec3(20.6, 20.4, 1.1)}, "job-a");  // job-a's contribution
  later = v2;
  later.InsertPoints({Vec3(40.5, 40.5, 1.0)}, "job-b");  // a later job
  auto undone = WithoutContribution(later, v1, v2);
  ASSERT_TRUE(undone.ok()) << undone.status().ToString();
  Tile expected = v1;
  expected.InsertPoints({Vec3(40.5, 40.5, 1.0)}, "job-b");
  for (size_t l = 0; l < 2; ++l) {
    const auto a = undone->SortedCells(l), b = expected.SortedCells(l);
    ASSERT_EQ(a.size(), b.size()) << l;
    for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a[i].stats.count, b[i].stats.count);
  }
  EXPECT_EQ(undone->provenance().count("job-a"), 0u);
  EXPECT_EQ(undone->provenance().count("job-b"), 1u);
  // The contribution is gone from the latest tile (a later job removed it): refused.
  EXPECT_EQ(WithoutContribution(v1, v1, v2).status().code(), StatusCode::kFailedPrecondition);
  EXPECT_TRUE(IsEmptyTile(Tile(TileKey{0, 0}, tc)));
  EXPECT_FALSE(IsEmptyTile(v1));
}

TEST(TileCells, MergeTileIntoAddsOrMovesIn) {
  const TileConfig tc = Config();
  std::map<TileKey, Tile> tiles;
  Tile a(TileKey{0, 0}, tc);
  a.InsertPoints({Vec3(1, 1, 1)}, "j");
  ASSERT_TRUE(MergeTileInto(a.key(), a, &tiles).ok());
  ASSERT_TRUE(MergeTileInto(a.key(), a, &tiles).ok());
  ASSERT_EQ(tiles.size(), 1u);
  EXPECT_EQ(tiles.at(a.key()).SortedCells(0)[0].stats.count, 2u);
}

}  // namespace
}  // namespace hdmap::core
