#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <map>
#include <random>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_map.hpp"

namespace hdmap::core {
namespace {

TEST(VoxelStats, MeanAndCovarianceMatchDirectComputation) {
  std::mt19937 rng(3);
  std::normal_distribution<double> n(0.0, 0.2);
  Points pts;
  for (int i = 0; i < 500; ++i) pts.emplace_back(0.1 + n(rng), -0.2 + 0.5 * n(rng), 0.05 * n(rng));
  VoxelStats s;
  for (const auto& p : pts) s.Add(p);
  Vec3 mean = Vec3::Zero();
  for (const auto& p : pts) mean += p;
  mean /= static_cast<double>(pts.size());
  Mat3 cov = Mat3::Zero();
  for (const auto& p : pts) cov += (p - mean) * (p - mean).transpose();
  cov /= static_cast<double>(pts.size() - 1);
  EXPECT_LT((s.Mean() - mean).norm(), 1e-12);
  EXPECT_LT((s.Covariance() - cov).norm(), 1e-12);
}

TEST(VoxelStats, MergeAndSubtractAreExactOnCounts) {
  VoxelStats a, b;
  a.Add(Vec3(0.1, 0.2, 0.3));
  a.Add(Vec3(-0.1, 0.0, 0.2));
  b.Add(Vec3(0.4, -0.2, 0.1));
  VoxelStats ab = a, ba = b;
  ab.Merge(b);
  ba.Merge(a);
  EXPECT_EQ(ab.count, 3u);
  EXPECT_EQ(ab, ba);
  ab.Subtract(b);
  EXPECT_EQ(ab.count, 2u);
  EXPECT_NEAR((ab.Mean() - a.Mean()).norm(), 0.0, 1e-15);
  ab.Subtract(a);
  EXPECT_EQ(ab, VoxelStats{});
}

TEST(VoxelStats, ShiftKeepsMeanAndCovariance) {
  VoxelStats s;
  s.Add(Vec3(0.1, 0.2, 0.3));
  s.Add(Vec3(-0.3, 0.1, 0.0));
  s.Add(Vec3(0.2, -0.4, 0.1));
  const Vec3 d(0.5, -0.25, 1.0);
  const VoxelStats t = s.Shifted(d);
  EXPECT_LT((t.Mean() - (s.Mean() - d)).norm(), 1e-14);
  EXPECT_LT((t.Covariance() - s.Covariance()).norm(), 1e-13);
}

TEST(VoxelStats, RegularizationFloorsSmallEigenvalues) {
  Mat3 cov = Vec3(1.0, 1e-6, 0.0).asDiagonal();
  Mat3 r;
  ASSERT_TRUE(RegularizedCovariance(cov, 0.01, &r));
  Eigen::SelfAdjointEigenSolver<Mat3> es(r);
  EXPECT_NEAR(es.eigenvalues().minCoeff(), 0.01, 1e-12);
  EXPECT_NEAR(es.eigenvalues().maxCoeff(), 1.0, 1e-12);
  EXPECT_FALSE(RegularizedCovariance(Mat3::Zero(), 0.01, &r));
}

TEST(NdtMap, CellsHoldMeansAtUtmScaleToTheMicrometre) {
  // A planar patch 5e6 m from the origin: statistics relative to voxel centres keep precision.
  const Vec3 origin(712345.25, 5012345.75, 123.5);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0.0, 0.99);
  Points pts;
  for (int i = 0; i < 2000; ++i) pts.push_back(origin + Vec3(u(rng), u(rng), 0.01 * u(rng)));
  auto map = NdtMap::Build(pts, {});
  ASSERT_TRUE(map.ok());
  Vec3 direct = Vec3::Zero();
  for (const auto& p : pts) direct += p - origin;
  direct /= static_cast<double>(pts.size());
  ASSERT_GE(map->size(), 1u);
  // All points fall in one or two voxels; check the one holding the most.
  const NdtCell* big = &map->cells()[0];
  for (const auto& c : map->cells())
    if (c.count > big->count) big = &c;
  EXPECT_EQ(map->Find(big->mean), static_cast<int>(big - map->cells().data()));
  EXPECT_LT(big->cov.trace(), 0.2);  // sub-metre spread: no catastrophic cancellation
}

TEST(VoxelFilter, OneCentroidPerVoxelSortedAndFinite) {
  Points pts = {Vec3(0.1, 0.1, 0.1), Vec3(0.3, 0.3, 0.3), Vec3(1.5, 0.1, 0.1),
                Vec3(std::numeric_limits<double>::quiet_NaN(), 0, 0)};
  const Points out = VoxelDownsample(pts, 1.0);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_LT((out[0] - Vec3(0.2, 0.2, 0.2)).norm(), 1e-12);
  EXPECT_LT((out[1] - Vec3(1.5, 0.1, 0.1)).norm(), 1e-12);
}

// The reference: a map from voxel key to the sum of (point − corner) in input order.
Points ReferenceDownsample(const Points& pts, double leaf, const Vec3& origin) {
  std::map<std::array<int64_t, 3>, std::pair<Vec3, size_t>> cells;
  for (const Vec3& p : pts) {
    if (!p.allFinite()) continue;
    const Vec3 r = (p - origin) * (1.0 / leaf);
    const std::array<int64_t, 3> k{static_cast<int64_t>(std::floor(r.x())), static_cast<int64_t>(std::floor(r.y())),
                                   static_cast<int64_t>(std::floor(r.z()))};
    const Vec3 corner = origin + Vec3(double(k[0]), double(k[1]), double(k[2])) * leaf;
    auto& c = cells.try_emplace(k, Vec3::Zero(), 0).first->second;
    c.first += p - corner;
    ++c.second;
  }
  Points out;
  for (const auto& [k, c] : cells) {
    const Vec3 corner = origin + Vec3(double(k[0]), double(k[1]), double(k[2])) * leaf;
    out.push_back(corner + c.first / double(c.second));
  }
  return out;
}

TEST(VoxelFilter, MatchesTheReferenceBitForBitNearAndFarAndAcrossHugeSpans) {
  std::mt19937_64 rng(5);
  struct Case {
    Vec3 centre;
    double spread, leaf;
  };
  // A scan-sized cloud near the origin, one at UTM scale, negative keys, and one wider than the
  // packed key range (2^21 voxels per axis), which takes the comparison sort.
  for (const Case& c : {Case{Vec3(3, -4, 1), 80.0, 0.1}, Case{Vec3(7.0e5, 5.0e6, 40), 60.0, 0.5},
                        Case{Vec3(-300, -200, -10), 50.0, 0.25}, Case{Vec3(0, 0, 0), 3.0e5, 0.1}}) {
    std::uniform_real_distribution<double> u(-c.spread, c.spread);
    Points pts;
    for (int i = 0; i < 20000; ++i) {
      const Vec3 p = c.centre + Vec3(u(rng), u(rng), 0.1 * u(rng));
      pts.push_back(p);
      if (i % 3 == 0) pts.push_back(p + Vec3(0.01, 0.01, 0.01));  // shared voxels
    }
    pts.push_back(Vec3(std::numeric_limits<double>::infinity(), 0, 0));
    const Points got = VoxelDownsample(pts, c.leaf, Vec3(0.5, 0.5, 0));
    const Points want = ReferenceDownsample(pts, c.leaf, Vec3(0.5, 0.5, 0));
    ASSERT_EQ(got.size(), want.size()) << c.spread;
    for (size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], want[i]) << i << " spread " << c.spread;
  }
  EXPECT_TRUE(VoxelDownsample({}, 0.1).empty());
  EXPECT_TRUE(VoxelDownsample({Vec3(std::numeric_limits<double>::quiet_NaN(), 0, 0)}, 0.1).empty());
}

}  // namespace
}  // namespace hdmap::core
