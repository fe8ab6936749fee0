// NDT on the real pairs of ../shared/data/real (skipped when the folder is absent), with the
// preprocessing of the baselines: outdoor 0.5 m / 0.2 m, room 0.2 m / 0.05 m, resolution 1 m.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::core {
namespace {

constexpr double kDeg = M_PI / 180.0;

struct RealPair {
  std::string name, source, target, reference;
  bool xyz_bin;
  double source_leaf, target_leaf;
  // Tolerance: the larger of 5 cm / 0.4° and ndt_omp DIRECT7's error on this pair (NDT issue table).
  double tol_m, tol_deg;
  bool offset_init;
  Pose init;
};

std::vector<RealPair> Pairs() {
  const Pose k07_offset = PoseFromXyzRpy(0.5, -0.3, 0.1, 1 * kDeg, -1 * kDeg, 3 * kDeg);
  std::vector<RealPair> v = {
      {"hdl32e", "koide3_ndt_omp/251371071.pcd", "koide3_ndt_omp/251370668.pcd", "koide3_fast_gicp/relative.txt",
       false, 0.5, 0.2, 0.05, 0.4, false, Pose::Identity()},
      {"room", "pcl_data/room_scan2.pcd", "pcl_data/room_scan1.pcd", "references/room_scan2_to_1_gicp_ref.txt", false,
       0.2, 0.05, 0.05, 0.4, false, PoseFromXyzRpy(1.79387, 0.720047, 0, 0, 0, 0.6931)},
      {"kitti00", "koide3_gtsam_points/kitti_00/000001.bin", "koide3_gtsam_points/kitti_00/000000.bin",
       "references/kitti00_T_0_1_gicp_ref.txt", true, 0.5, 0.2, 0.05, 0.4, false, Pose::Identity()},
  };
  for (int i = 0; i < 4; ++i) {
    const std::string d = "koide3_gtsam_points/kitti_07_dump/00000";
    v.push_back({"kitti07_" + std::to_string(i), d + std::to_string(i + 1) + "/points.bin",
                 d + std::to_string(i) + "/points.bin",
                 "references/kitti07_T_" + std::to_string(i) + "_" + std::to_string(i + 1) + "_graph.txt", true, 0.5,
                 0.2, i == 1 ? 0.071 : 0.05, 0.4, true, k07_offset});
  }
  return v;
}

struct Loaded {
  Points source;
  NdtPyramid map;
  Pose ref, init;
};

Loaded Load(const std::string& dir, const RealPair& p) {
  tools::CloudReadOptions ro;
  if (p.xyz_bin) ro.bin_fields = tools::BinFields::kXyz;
  auto s = tools::ReadCloud(dir + "/" + p.source, ro);
  auto t = tools::ReadCloud(dir + "/" + p.target, ro);
  auto r = tools::ReadMatrixFile(dir + "/" + p.reference);
  EXPECT_TRUE(s.ok() && t.ok() && r.ok());
  auto pyr = NdtPyramid::Build(VoxelDownsample(t->points, p.target_leaf), {3.0, 1.0});
  EXPECT_TRUE(pyr.ok());
  return {VoxelDownsample(s->points, p.source_leaf), *pyr, *r, p.offset_init ? *r * p.init : p.init};
}

TEST(NdtReal, RecoversTheReferenceOnEveryPair) {
  const std::string dir = testing::RealDataDir();
  if (dir.empty()) GTEST_SKIP() << "../shared/data/real not present";
  for (const auto& p : Pairs()) {
    const Loaded l = Load(dir, p);
    auto a = Align(l.map, l.source, l.init);
    ASSERT_TRUE(a.ok()) << p.name;
    EXPECT_TRUE(a->converged) << p.name;
    EXPECT_LT((a->transform.translation() - l.ref.translation()).norm(), p.tol_m) << p.name;
    EXPECT_LT(RotationAngle(a->transform.linear(), l.ref.linear()), p.tol_deg * kDeg) << p.name;
    EXPECT_FALSE(a->degenerate) << p.name << " " << a->translation_condition << " " << a->rotation_condition;
  }
}

TEST(NdtReal, CovarianceMatchesTheSpreadOverPerturbedStarts) {
  const std::string dir = testing::RealDataDir();
  if (dir.empty()) GTEST_SKIP() << "../shared/data/real not present";
  const RealPair p = Pairs()[0];  // the HDL-32E pair
  const Loaded l = Load(dir, p);
  // Resample the source (bootstrap over points) to get the sampling spread of the estimate, and
  // perturb the start: the spread of the results is what the covariance claims to predict.
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> xy(-0.5, 0.5), yaw(-2 * kDeg, 2 * kDeg);
  std::uniform_int_distribution<size_t> pick(0, l.source.size() - 1);
  std::vector<Vec6> xs;
  Mat6 cov_mean = Mat6::Zero();
  const int n = 30;
  const Vec3 pbar = ScanCentroid(l.source);  // one fixed point: the covariance's pivot (to ~cm)
  for (int i = 0; i < n; ++i) {
    Points boot(l.source.size());
    for (auto& q : boot) q = l.source[pick(rng)];
    auto a = Align(l.map, boot, PoseFromXyzRpy(xy(rng), xy(rng), 0, 0, 0, yaw(rng)) * l.init);
    ASSERT_TRUE(a.ok());
    Vec6 x;
    x.head<3>() = a->transform * pbar;
    const Eigen::AngleAxisd aa(a->transform.linear());
    x.tail<3>() = aa.axis() * aa.angle();
    xs.push_back(x);
    cov_mean += a->covariance / n;
  }
  Vec6 mean = Vec6::Zero();
  for (const auto& x : xs) mean += x / n;
  Vec6 var = Vec6::Zero();
  for (const auto& x : xs) var += (x - mean).cwiseAbs2() / (n - 1);
  for (int k = 0; k < 6; ++k) {
    const double sd_spread = std::sqrt(var[k]), sd_cov = std::sqrt(cov_mean(k, k));
    std::printf("param %d: spread sd %.5g, covariance sd %.5g, ratio %.2f\n", k, sd_spread, sd_cov, sd_cov / sd_spread);
    EXPECT_LT(sd_cov, 3.0 * sd_spread) << k;
    EXPECT_GT(sd_cov, sd_spread / 3.0) << k;
  }
}

}  // namespace
}  // namespace hdmap::core
