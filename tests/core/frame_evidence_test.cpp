// core::FrameEvidence: the evidence rule of a map being built (hits where the points are, misses
// along the rays short of their end and clear of the hits), on hand-made frames whose cells can
// be counted.
#include "hdmap/core/tile/frame_evidence.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <set>
#include <tuple>
#include <vector>

namespace hdmap::core {
namespace {

FrameEvidence Rule(const FrameEvidenceConfig& c = {}) {
  auto r = FrameEvidence::Create(c);
  EXPECT_TRUE(r.ok()) << r.status().ToString();
  return std::move(*r);
}

TEST(FrameEvidence, OneRayHitsItsEndCellAndMissesTheCellsBeforeItsSkip) {
  FrameEvidence rule = Rule();  // 0.5 m cells, skip 1, clearance 1
  const Vec3 origin(0.25, 0.25, 0.25);
  const Points pts = {Vec3(10.25, 0.25, 0.25), Vec3(10.3, 0.3, 0.2)};  // one cell, x index 20
  for (int call = 0; call < 2; ++call) {  // the scratch bit sets are clear again after a call
    auto obs = rule.Observe(pts, origin, 42);
    ASSERT_TRUE(obs.ok()) << obs.status().ToString();
    EXPECT_EQ(obs->rays, 1u);
    ASSERT_EQ(obs->hits, 1u);
    ASSERT_EQ(obs->cells.size(), 1u + 19u);  // misses in cells 0..18: not the end cell nor the one before
    EXPECT_EQ(obs->cells[0].key, VoxelKey(20, 0, 0));
    EXPECT_EQ(obs->cells[0].cell.hits, 1u);
    EXPECT_EQ(obs->cells[0].cell.misses, 0u);
    for (size_t i = 1; i < obs->cells.size(); ++i) {
      EXPECT_EQ(obs->cells[i].key, VoxelKey(static_cast<int>(i) - 1, 0, 0));
      EXPECT_EQ(obs->cells[i].cell.hits, 0u);
      EXPECT_EQ(obs->cells[i].cell.misses, 1u);
      EXPECT_EQ(obs->cells[i].cell.last_observed_ns, 42);
    }
  }
}

TEST(FrameEvidence, NoMissNearAHitAndAtMostOneObservationPerCell) {
  FrameEvidenceConfig c;
  c.skip_cells = 0;
  c.hit_clearance_cells = 2;
  FrameEvidence rule = Rule(c);
  const Vec3 origin(0.25, 0.25, 0.25);
  // A far point and a near one just beside its ray: the ray's cells within 2 cells of the near
  // hit get no miss, and the far ray's cells are each missed once although two rays share them.
  const Points pts = {Vec3(10.25, 0.25, 0.25), Vec3(10.25, 0.75, 0.25), Vec3(4.25, 1.25, 0.25)};
  auto obs = rule.Observe(pts, origin, 7);
  ASSERT_TRUE(obs.ok());
  EXPECT_EQ(obs->hits, 3u);
  std::set<std::tuple<int, int, int>> seen;
  for (size_t i = 0; i < obs->cells.size(); ++i) {
    const VoxelKey& k = obs->cells[i].key;
    EXPECT_TRUE(seen.insert({k.x(), k.y(), k.z()}).second) << "a cell observed twice";
    if (i < obs->hits) continue;
    const VoxelKey near_hit(8, 2, 0);
    const int cheb =
        std::max({std::abs(k.x() - near_hit.x()), std::abs(k.y() - near_hit.y()), std::abs(k.z() - near_hit.z())});
    EXPECT_GT(cheb, 2) << "a miss within the clearance of a hit at x " << k.x() << " y " << k.y();
  }
  EXPECT_GT(obs->cells.size() - obs->hits, 10u);
}

TEST(FrameEvidence, RaysStopAtTheMaximumRange) {
  FrameEvidenceConfig c;
  c.max_range_m = 5.0;
  FrameEvidence rule = Rule(c);
  auto obs = rule.Observe({Vec3(20.25, 0.25, 0.25)}, Vec3(0.25, 0.25, 0.25), 1);
  ASSERT_TRUE(obs.ok());
  size_t misses = 0;
  for (size_t i = obs->hits; i < obs->cells.size(); ++i) {
    EXPECT_LE(obs->cells[i].key.x(), 10) << "a miss beyond the range";
    ++misses;
  }
  EXPECT_GE(misses, 10u);  // a truncated ray is missed up to its end
}

TEST(FrameEvidence, BadSettingsAndPositionsAreRefused) {
  for (auto bad : std::vector<std::function<void(FrameEvidenceConfig&)>>{
           [](FrameEvidenceConfig& c) { c.resolution_m = 0; },
           [](FrameEvidenceConfig& c) { c.max_range_m = std::nan(""); },
           [](FrameEvidenceConfig& c) { c.max_range_m = 500; }, [](FrameEvidenceConfig& c) { c.min_range_m = -1; },
           [](FrameEvidenceConfig& c) { c.skip_cells = -1; },
           [](FrameEvidenceConfig& c) { c.hit_clearance_cells = 4; }}) {
    FrameEvidenceConfig c;
    bad(c);
    EXPECT_EQ(FrameEvidence::Create(c).status().code(), StatusCode::kInvalidArgument);
  }
  FrameEvidence rule = Rule();
  EXPECT_EQ(rule.Observe({Vec3(1, 1, 1)}, Vec3(std::nan(""), 0, 0), 1).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(rule.Observe({Vec3(1, 1, 1)}, Vec3(1e12, 0, 0), 1).status().code(), StatusCode::kInvalidArgument);
  auto obs = rule.Observe({Vec3(std::nan(""), 0, 0), Vec3(1e12, 0, 0)}, Vec3::Zero(), 1);  // ignored points
  ASSERT_TRUE(obs.ok());
  EXPECT_EQ(obs->hits, 0u);
}

}  // namespace
}  // namespace hdmap::core
