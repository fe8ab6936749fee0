/// @file voxel_stats.hpp
/// @brief Gaussian sufficient statistics of the points in one voxel: the shared cell type of the
/// NDT engine, the tiles (their NDT layers) and the drive-log map builder.
///
/// A voxel keeps count n, sum S = Σx and the sum of outer products Q = Σxxᵀ, in double, with x
/// relative to a *local* origin (hdmap uses each voxel's own centre), never absolute map/UTM
/// coordinates: at 5·10⁶ m the squares would lose the millimetres. Because these are sums,
/// inserting a point is O(1), and merging two voxels, or subtracting a drive's contribution, is
/// addition/subtraction: associative and commutative (counts exactly, moments to rounding).
///
/// Mean and covariance are derived on read; the regularized covariance (eigenvalue floor relative
/// to the largest eigenvalue, as PCL and Autoware do) is a view, never stored.
///
/// @code
///   VoxelStats s;
///   for (const Vec3& p : pts) s.Add(p - voxel_centre);
///   Vec3 mean = voxel_centre + s.Mean();
///   Mat3 cov = RegularizedCovariance(s.Covariance(), 0.01);
/// @endcode
#pragma once

#include <cstdint>

#include <Eigen/Eigenvalues>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/geometry/voxel_key.hpp"

namespace hdmap::core {

struct VoxelStats {
  uint64_t count = 0;
  double sum[3] = {0, 0, 0};              ///< Σx (local coordinates, m)
  double sum_sq[6] = {0, 0, 0, 0, 0, 0};  ///< Σxxᵀ upper triangle: xx xy xz yy yz zz (m²)

  /// Adds one point given relative to this voxel's local origin.
  void Add(const Vec3& p) {
    ++count;
    sum[0] += p.x();
    sum[1] += p.y();
    sum[2] += p.z();
    sum_sq[0] += p.x() * p.x();
    sum_sq[1] += p.x() * p.y();
    sum_sq[2] += p.x() * p.z();
    sum_sq[3] += p.y() * p.y();
    sum_sq[4] += p.y() * p.z();
    sum_sq[5] += p.z() * p.z();
  }
  /// Adds another voxel's statistics (same local origin).
  void Merge(const VoxelStats& o) {
    count += o.count;
    for (int i = 0; i < 3; ++i) sum[i] += o.sum[i];
    for (int i = 0; i < 6; ++i) sum_sq[i] += o.sum_sq[i];
  }
  /// Removes a contribution previously merged in. Requires o.count <= count.
  void Subtract(const VoxelStats& o) {
    count -= o.count;
    for (int i = 0; i < 3; ++i) sum[i] -= o.sum[i];
    for (int i = 0; i < 6; ++i) sum_sq[i] -= o.sum_sq[i];
    if (count == 0) *this = VoxelStats{};  // exact zero, no rounding residue
  }
  /// The same statistics expressed relative to an origin moved by `delta` (x' = x - delta).
  VoxelStats Shifted(const Vec3& delta) const {
    VoxelStats r = *this;
    const double n = static_cast<double>(count);
    const Vec3 s(sum[0], sum[1], sum[2]);
    const Mat3 q = SumSq() - s * delta.transpose() - delta * s.transpose() + n * delta * delta.transpose();
    for (int i = 0; i < 3; ++i) r.sum[i] = s[i] - n * delta[i];
    r.SetSumSq(q);
    return r;
  }

  Vec3 Sum() const { return {sum[0], sum[1], sum[2]}; }
  Mat3 SumSq() const {
    Mat3 m;
    m << sum_sq[0], sum_sq[1], sum_sq[2], sum_sq[1], sum_sq[3], sum_sq[4], sum_sq[2], sum_sq[4], sum_sq[5];
    return m;
  }
  void SetSumSq(const Mat3& m) {
    sum_sq[0] = m(0, 0);
    sum_sq[1] = m(0, 1);
    sum_sq[2] = m(0, 2);
    sum_sq[3] = m(1, 1);
    sum_sq[4] = m(1, 2);
    sum_sq[5] = m(2, 2);
  }
  /// Mean relative to the local origin (requires count > 0).
  Vec3 Mean() const { return Sum() / static_cast<double>(count); }
  /// Unbiased sample covariance (requires count > 1), unregularized.
  Mat3 Covariance() const {
    const double n = static_cast<double>(count);
    const Vec3 s = Sum();
    return (SumSq() - s * s.transpose() / n) / (n - 1.0);
  }
  bool operator==(const VoxelStats& o) const {
    if (count != o.count) return false;
    for (int i = 0; i < 3; ++i)
      if (sum[i] != o.sum[i]) return false;
    for (int i = 0; i < 6; ++i)
      if (sum_sq[i] != o.sum_sq[i]) return false;
    return true;
  }
};
static_assert(sizeof(VoxelStats) == 80);

/// Covariance with its eigenvalues floored at `floor_ratio` × the largest (PCL/Autoware use 0.01),
/// so it is invertible and its inverse bounded. Returns false if the largest eigenvalue is not
/// positive (a degenerate voxel that should not be used).
inline bool RegularizedCovariance(const Mat3& cov, double floor_ratio, Mat3* out) {
  Eigen::SelfAdjointEigenSolver<Mat3> es(cov);
  Vec3 ev = es.eigenvalues();
  const double max_ev = ev.maxCoeff();
  if (!(max_ev > 0.0) || !std::isfinite(max_ev)) return false;
  const double floor = floor_ratio * max_ev;
  for (int i = 0; i < 3; ++i) ev[i] = std::max(ev[i], floor);
  *out = es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
  return true;
}

}  // namespace hdmap::core
