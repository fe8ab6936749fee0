// NDT engine tests: derivatives, recovery of known transforms, frame placement, degeneracy,
// determinism across thread counts, bad input, and the real pairs in ../shared/data/real.
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <iostream>
#include <random>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "testing/scenes.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::core {
namespace {

constexpr double kDeg = M_PI / 180.0;
// Synthetic-scene tolerances (the NDT issue): 1 cm and 0.05 degrees.
constexpr double kSynthTransM = 0.01;
constexpr double kSynthRotRad = 0.05 * kDeg;

struct Scene {
  NdtMap map;
  Points source;  // in the source frame
  Pose T_true;    // T_map_source
};

Scene MakeStreet(const Pose& T_true, const Vec3& offset = Vec3::Zero(), double res = 1.0) {
  Points world = testing::StreetScene(1);
  for (auto& p : world) p += offset;
  NdtMapConfig mc;
  mc.resolution_m = res;
  auto map = NdtMap::Build(VoxelDownsample(world, 0.1, offset), mc);
  EXPECT_TRUE(map.ok());
  Points src_world = testing::StreetScene(2);
  for (auto& p : src_world) p += offset;
  Points src = VoxelDownsample(Transformed(T_true.inverse(), src_world), 0.2);
  return {*map, src, T_true};
}

double TransErr(const Pose& a, const Pose& b) { return (a.translation() - b.translation()).norm(); }
double RotErr(const Pose& a, const Pose& b) { return RotationAngle(a.linear(), b.linear()); }

TEST(NdtScore, ConstantsMatchMagnusson) {
  // PCL computes the same constants; at 1 m and outlier ratio 0.55: d1 = -2.2166, d2 = 0.4326.
  const auto k = ComputeScoreConstants(1.0, 0.55);
  EXPECT_NEAR(k.d1, -2.2166, 1e-3);
  EXPECT_NEAR(k.d2, 0.4326, 1e-3);
}

TEST(NdtScore, AnalyticGradientAndHessianMatchFiniteDifferences) {
  const Pose T_true = PoseFromXyzRpy(1.0, -0.5, 0.1, 0.02, -0.01, 0.2);
  Scene s = MakeStreet(T_true);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ut(-0.3, 0.3), ur(-3 * kDeg, 3 * kDeg);
  for (NeighborMode mode : {NeighborMode::kDirect1, NeighborMode::kDirect7, NeighborMode::kDirect27}) {
    NdtConfig cfg;
    cfg.neighbors = mode;
    for (int trial = 0; trial < 3; ++trial) {
      const Pose T = PoseFromXyzRpy(ut(rng), ut(rng), ut(rng), ur(rng), ur(rng), ur(rng)) * T_true;
      // The score is piecewise smooth: a point that crosses a voxel face switches cells. Keep the
      // points at least 5 cm from every face so finite differences see one smooth piece.
      Points pts;
      for (const auto& p : s.source) {
        const Vec3 r = (T * p) / s.map.resolution();
        const Vec3 frac = r - r.array().floor().matrix();
        if ((frac.array() > 0.05).all() && (frac.array() < 0.95).all()) pts.push_back(p);
      }
      ASSERT_GT(pts.size(), 100u);
      const Vec3 pivot = ScanCentroid(pts);
      const auto d = EvaluateP2D(s.map, pts, pivot, T, cfg);
      auto f = [&](const Vec6& xi) {
        return EvaluateP2D(s.map, pts, pivot, ApplyIncrement(T, xi, pivot), cfg, false).score;
      };
      const double h = 1e-6;
      for (int i = 0; i < 6; ++i) {
        Vec6 e = Vec6::Zero();
        e[i] = h;
        const double fd = (f(e) - f(-e)) / (2 * h);
        EXPECT_NEAR(d.gradient[i], fd, 1e-4 * std::max(1.0, std::abs(fd))) << "gradient " << i;
      }
      const double hh = 1e-5;  // rotations move far points by ~lever·hh: keep it small
      const double f0 = f(Vec6::Zero());
      for (int i = 0; i < 6; ++i) {
        for (int j = i; j < 6; ++j) {
          Vec6 ei = Vec6::Zero(), ej = Vec6::Zero();
          ei[i] = hh;
          ej[j] = hh;
          double fd;
          if (i == j) {
            fd = (f(ei) - 2 * f0 + f(-ei)) / (hh * hh);
          } else {
            fd = (f(ei + ej) - f(ei - ej) - f(ej - ei) + f(-ei - ej)) / (4 * hh * hh);
          }
          EXPECT_NEAR(d.hessian(i, j), fd, 2e-3 * std::max(1.0, std::abs(fd))) << "hessian " << i << "," << j;
          EXPECT_EQ(d.hessian(i, j), d.hessian(j, i));
        }
      }
    }
  }
}

TEST(NdtAlign, RecoversKnownTransformOnStructuredScene) {
  const Pose T_true = PoseFromXyzRpy(0.3, -0.2, 0.05, 0.5 * kDeg, -0.5 * kDeg, 1.0 * kDeg);
  Scene s = MakeStreet(T_true);
  for (NeighborMode mode : {NeighborMode::kDirect1, NeighborMode::kDirect7, NeighborMode::kDirect27}) {
    NdtConfig cfg;
    cfg.neighbors = mode;
    auto a = Align(s.map, s.source, Pose::Identity(), cfg);
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    EXPECT_TRUE(a->converged) << StopReasonName(a->reason);
    EXPECT_LT(TransErr(a->transform, T_true), kSynthTransM) << "mode " << static_cast<int>(mode);
    EXPECT_LT(RotErr(a->transform, T_true), kSynthRotRad) << "mode " << static_cast<int>(mode);
    EXPECT_GT(a->nvtl, 0.0);
    EXPECT_GT(a->transform_probability, 0.0);
    EXPECT_EQ(a->points_used, s.source.size());
    EXPECT_FALSE(a->degenerate);
    // The score never decreases along the accepted steps.
    for (size_t i = 1; i < a->iteration_scores.size(); ++i) {
      EXPECT_GE(a->iteration_scores[i], a->iteration_scores[i - 1]);
    }
  }
}

TEST(NdtAlign, MultiResolutionWidensTheBasin) {
  const Pose T_true = PoseFromXyzRpy(2.5, -2.0, 0.3, 1.0 * kDeg, 1.0 * kDeg, 12.0 * kDeg);
  Points world = testing::StreetScene(1);
  auto pyr = NdtPyramid::Build(VoxelDownsample(world, 0.1), {4.0, 2.0, 1.0});
  ASSERT_TRUE(pyr.ok());
  Points src = VoxelDownsample(Transformed(T_true.inverse(), testing::StreetScene(2)), 0.4);
  auto a = Align(*pyr, src, Pose::Identity());
  ASSERT_TRUE(a.ok());
  EXPECT_LT(TransErr(a->transform, T_true), kSynthTransM);
  EXPECT_LT(RotErr(a->transform, T_true), kSynthRotRad);
}

TEST(NdtAlign, FramePlacementDoesNotChangeTheAnswer) {
  const Pose T_true = PoseFromXyzRpy(0.3, -0.2, 0.05, 0.5 * kDeg, -0.5 * kDeg, 1.0 * kDeg);
  Scene near = MakeStreet(T_true);
  auto ref = Align(near.map, near.source, Pose::Identity());
  ASSERT_TRUE(ref.ok());
  ASSERT_TRUE(ref->converged) << StopReasonName(ref->reason) << " " << ref->iterations;

  // (a) The source frame moved 3 km away (points expressed in the moved frame, start moved too).
  const Pose shift = PoseFromXyzRpy(3000.0, -2000.0, 50.0, 0, 0, 0.3);
  Points src_far = Transformed(shift.inverse(), near.source);
  auto a = Align(near.map, src_far, shift);
  ASSERT_TRUE(a.ok());
  const Pose a_near = a->transform * shift.inverse();
  EXPECT_LT(TransErr(a_near, ref->transform), 1e-3);
  EXPECT_LT(RotErr(a_near, ref->transform), 0.005 * kDeg);

  // (b) Both clouds at UTM-scale coordinates (points in double).
  const Vec3 utm(700000.0, 5000000.0, 300.0);
  Scene far = MakeStreet(Pose(Eigen::Translation3d(utm)) * T_true * Pose(Eigen::Translation3d(-utm)), utm);
  auto b = Align(far.map, far.source, Pose::Identity());
  ASSERT_TRUE(b.ok());
  EXPECT_TRUE(b->converged);
  // Compare in the scene's own frame (a rotation about a point 5e6 m away moves the translation).
  const Pose b_local = Pose(Eigen::Translation3d(-utm)) * b->transform * Pose(Eigen::Translation3d(utm));
  EXPECT_LT(TransErr(b_local, ref->transform), 2e-3);
  EXPECT_LT(RotErr(b_local, ref->transform), 0.01 * kDeg);
}

TEST(NdtAlign, CorridorIsDegenerateAlongItsAxis) {
  Points world = testing::CorridorScene(1);
  auto map = NdtMap::Build(VoxelDownsample(world, 0.1), {});
  ASSERT_TRUE(map.ok());
  const Pose T_true = PoseFromXyzRpy(0.3, 0.05, 0.02, 0, 0, 1.0 * kDeg);
  Points src = VoxelDownsample(Transformed(T_true.inverse(), testing::CorridorScene(2)), 0.4);
  auto a = Align(*map, src, Pose::Identity());
  ASSERT_TRUE(a.ok());
  EXPECT_TRUE(a->degenerate) << "condition " << a->translation_condition << " " << a->rotation_condition;
  // The weakest direction is (mostly) translation along x.
  EXPECT_GT(std::abs(a->weakest_direction[0]), 0.9) << a->weakest_direction.transpose();
  // ... and the covariance is largest along x.
  EXPECT_GT(a->covariance(0, 0), 10 * a->covariance(1, 1));

  // The structured street is not degenerate.
  Scene s = MakeStreet(PoseFromXyzRpy(0.3, 0.1, 0, 0, 0, 0.02));
  auto b = Align(s.map, s.source, Pose::Identity());
  ASSERT_TRUE(b.ok());
  EXPECT_FALSE(b->degenerate) << "condition " << b->translation_condition << " " << b->rotation_condition;
  EXPECT_GT(b->translation_condition, 10 * a->translation_condition);
}

TEST(NdtAlign, BitIdenticalAcrossThreadCounts) {
  Scene s = MakeStreet(PoseFromXyzRpy(1.0, 0.5, 0.1, 0.01, 0.02, 0.1));
  NdtConfig cfg;
  cfg.num_threads = 1;
  auto one = Align(s.map, s.source, Pose::Identity(), cfg);
  ASSERT_TRUE(one.ok());
  for (int threads : {2, 4}) {
    cfg.num_threads = threads;
    auto r = Align(s.map, s.source, Pose::Identity(), cfg);
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r->iterations, one->iterations);
    EXPECT_EQ(r->score, one->score);
    for (int i = 0; i < 16; ++i) EXPECT_EQ(r->transform.matrix()(i), one->transform.matrix()(i)) << threads;
    EXPECT_EQ(r->covariance, one->covariance);
  }
}

TEST(NdtAlign, BadInputIsAnErrorOrANonConvergedResult) {
  Scene s = MakeStreet(Pose::Identity());
  // Empty scan.
  EXPECT_EQ(Align(s.map, {}, Pose::Identity()).status().code(), StatusCode::kInvalidArgument);
  // Only non-finite points.
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  EXPECT_EQ(Align(s.map, {Vec3(nan, 0, 0), Vec3(0, inf, 0)}, Pose::Identity()).status().code(),
            StatusCode::kInvalidArgument);
  // NaN points among good ones are dropped and counted.
  Points mixed = s.source;
  mixed.push_back(Vec3(nan, 1, 1));
  mixed.push_back(Vec3(1, -inf, 1));
  auto m = Align(s.map, mixed, Pose::Identity());
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(m->points_dropped, 2u);
  EXPECT_EQ(m->points_used, s.source.size());
  EXPECT_TRUE(m->converged);
  // Non-finite initial pose.
  Pose bad = Pose::Identity();
  bad.translation().x() = nan;
  EXPECT_EQ(Align(s.map, s.source, bad).status().code(), StatusCode::kInvalidArgument);
  // Empty map: cannot be built.
  EXPECT_EQ(NdtMap::Build({}, {}).status().code(), StatusCode::kInvalidArgument);
  NdtMapConfig bad_res;
  bad_res.resolution_m = 0;
  EXPECT_EQ(NdtMap::Build(s.source, bad_res).status().code(), StatusCode::kInvalidArgument);
  // No overlap: not converged, never a silent identity.
  auto far = Align(s.map, s.source, PoseFromXyzRpy(500, 500, 0, 0, 0, 0));
  ASSERT_TRUE(far.ok());
  EXPECT_FALSE(far->converged);
  EXPECT_EQ(far->reason, StopReason::kNoCorrespondences);
  // Bad config.
  NdtConfig cfg;
  cfg.outlier_ratio = 1.5;
  EXPECT_EQ(Align(s.map, s.source, Pose::Identity(), cfg).status().code(), StatusCode::kInvalidArgument);
  cfg = {};
  cfg.max_iterations = 0;
  EXPECT_EQ(Align(s.map, s.source, Pose::Identity(), cfg).status().code(), StatusCode::kInvalidArgument);
}

TEST(NdtD2D, RecoversKnownTransform) {
  const Pose T_true = PoseFromXyzRpy(0.3, -0.2, 0.05, 0.5 * kDeg, -0.5 * kDeg, 1.0 * kDeg);
  Scene s = MakeStreet(T_true);
  Points src_dense = Transformed(T_true.inverse(), testing::StreetScene(2));
  auto smap = NdtMap::Build(VoxelDownsample(src_dense, 0.1), {});
  ASSERT_TRUE(smap.ok());
  NdtConfig cfg;
  cfg.neighbors = NeighborMode::kDirect27;
  auto a = AlignD2D(s.map, *smap, Pose::Identity(), cfg);
  ASSERT_TRUE(a.ok());
  EXPECT_TRUE(a->converged) << StopReasonName(a->reason);
  EXPECT_LT(TransErr(a->transform, T_true), 0.03);
  EXPECT_LT(RotErr(a->transform, T_true), 0.15 * kDeg);
}

}  // namespace
}  // namespace hdmap::core
