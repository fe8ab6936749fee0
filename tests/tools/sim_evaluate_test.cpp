// Scoring against the simulator's truth (tools/sim/evaluate.hpp): decidable masks and how a
// moved object's two truths count their observations.
#include <gtest/gtest.h>

#include "hdmap/tools/sim/evaluate.hpp"

namespace hdmap::tools::sim {
namespace {

MaskVoxel V(int x, VoxelChange c, uint32_t id, uint32_t obs) {
  MaskVoxel v;
  v.ix = x;
  v.change = c;
  v.change_id = id;
  v.observations = obs;
  return v;
}

ChangeMask TwoChanges(uint32_t a0, uint32_t a1, uint32_t r0, uint32_t r1) {
  ChangeMask m;
  m.regions.resize(2);
  m.regions[0].change_id = 0;
  m.regions[1].change_id = 1;
  m.voxels = {V(0, VoxelChange::kAdded, 0, a0), V(1, VoxelChange::kAdded, 0, a1), V(2, VoxelChange::kRemoved, 1, r0),
              V(3, VoxelChange::kRemoved, 1, r1)};
  return m;
}

TEST(DecidableMask, KeepsTheDrivesCountsOnlyWhereTheMappingDriveKnewTheVoxel) {
  const ChangeMask drive = TwoChanges(5, 7, 3, 0);
  const ChangeMask base = TwoChanges(0, 2, 9, 9);
  auto d = DecidableMask(drive, base);
  ASSERT_TRUE(d.ok()) << d.status().message();
  ASSERT_EQ(d->voxels.size(), 4u);
  EXPECT_EQ(d->voxels[0].observations, 0u);  // the mapping drive never saw it
  EXPECT_EQ(d->voxels[1].observations, 7u);  // both saw it: the drive's count
  EXPECT_EQ(d->voxels[2].observations, 3u);
  EXPECT_EQ(d->voxels[3].observations, 0u);  // the drive never saw it
  EXPECT_EQ(d->regions[0].observed_added, 1u);
  EXPECT_EQ(d->regions[1].observed_removed, 1u);
}

TEST(DecidableMask, DifferentMasksAreAnError) {
  ChangeMask a = TwoChanges(1, 1, 1, 1), b = a;
  b.voxels.pop_back();
  EXPECT_EQ(DecidableMask(a, b).status().code(), StatusCode::kInvalidArgument);
  b = a;
  b.voxels[2].ix = 9;
  EXPECT_EQ(DecidableMask(a, b).status().code(), StatusCode::kInvalidArgument);
  b = a;
  b.resolution_m = 0.25;
  EXPECT_EQ(DecidableMask(a, b).status().code(), StatusCode::kInvalidArgument);
}

TEST(TruthFromRecords, AMovedObjectsHalvesCountTheirOwnVoxels) {
  ChangeRecord moved;
  moved.id = 0;
  moved.type = ChangeType::kMoved;
  moved.has_before = moved.has_after = true;
  moved.before.center = Vec3(0, 0, 1);
  moved.after.center = Vec3(20, 0, 1);
  moved.before.half = moved.after.half = Vec3(2, 1, 1);
  ChangeMask mask;
  mask.regions.resize(1);
  // Only the new place was observed (two added voxels); the old place not at all.
  mask.voxels = {V(40, VoxelChange::kAdded, 0, 4), V(41, VoxelChange::kAdded, 0, 1), V(0, VoxelChange::kRemoved, 0, 0)};
  const auto truths = TruthFromRecords({moved}, mask);
  ASSERT_EQ(truths.size(), 2u);
  EXPECT_EQ(truths[0].type, "moved-from");
  EXPECT_EQ(truths[0].observed_voxels, 0u);
  EXPECT_EQ(truths[1].type, "moved-to");
  EXPECT_EQ(truths[1].observed_voxels, 2u);
  // A region at the new place finds every observable truth: the old place is not one.
  const MatchResult m = MatchRegions(truths, {DetectedBox{Vec3(18.5, -1, 0), Vec3(21.5, 1, 2)}});
  EXPECT_EQ(m.observable_truths, 1u);
  EXPECT_EQ(m.matched_observable_truths, 1u);
  EXPECT_DOUBLE_EQ(m.recall, 1.0);
  EXPECT_EQ(m.truth_matched, (std::vector<bool>{false, true}));
}

}  // namespace
}  // namespace hdmap::tools::sim
