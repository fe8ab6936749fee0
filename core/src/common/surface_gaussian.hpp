// Internal (core/src only): the surface model shared by dynamic removal and change detection: a
// regularized Gaussian per voxel, packed in floats, and the ray-crossing test against it.
#pragma once

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/ndt/voxel_stats.hpp"

namespace hdmap::core::internal {

/// Closed-form 3×3 symmetric eigen decomposition (eigenvalues ascending); several times faster
/// than the iterative solver, accurate enough for surface shapes.
inline Eigen::SelfAdjointEigenSolver<Mat3> Eigen3(const Mat3& m) {
  Eigen::SelfAdjointEigenSolver<Mat3> es;
  es.computeDirect(m);
  return es;
}

struct SurfaceParams {
  double eigenvalue_floor_ratio = 0.01;  // as NDT
  double sigma_floor_m = 0.03;           // isotropic σ added (m)
  uint32_t min_gaussian_points = 3;      // fewer: isotropic blob of blob_sigma
  double blob_sigma = 0.125;             // σ of that blob (m)
  double planar_ratio = 0.1;             // λmin ≤ r·λmid and λmid ≥ r·λmax
};

/// A voxel's surface: mean relative to the voxel's local origin, inverse covariance, plane normal.
struct PackedSurface {
  float mean[3] = {0, 0, 0};
  float a[6] = {0, 0, 0, 0, 0, 0};  // inverse covariance, upper triangle xx xy xz yy yz zz (1/m²)
  float normal[3] = {0, 0, 0};
  uint8_t planar = 0;
  uint8_t valid = 0;

  Vec3 Mean() const { return {mean[0], mean[1], mean[2]}; }
  Vec3 Normal() const { return {normal[0], normal[1], normal[2]}; }
  Mat3 A() const {
    Mat3 m;
    m << a[0], a[1], a[2], a[1], a[3], a[4], a[2], a[4], a[5];
    return m;
  }
};

/// A valid, non-planar surface from a mean and an inverse covariance.
inline PackedSurface Pack(const Vec3& mean, const Mat3& a) {
  PackedSurface out;
  for (int i = 0; i < 3; ++i) out.mean[i] = static_cast<float>(mean[i]);
  out.a[0] = static_cast<float>(a(0, 0));
  out.a[1] = static_cast<float>(a(0, 1));
  out.a[2] = static_cast<float>(a(0, 2));
  out.a[3] = static_cast<float>(a(1, 1));
  out.a[4] = static_cast<float>(a(1, 2));
  out.a[5] = static_cast<float>(a(2, 2));
  out.valid = 1;
  return out;
}

/// Builds the surface of `s` (statistics relative to the voxel's local origin). Empty stats give
/// an invalid surface.
inline PackedSurface MakeSurface(const VoxelStats& s, const SurfaceParams& p) {
  PackedSurface out;
  if (s.count == 0) return out;
  const Vec3 mean = s.Mean();
  Mat3 cov = Mat3::Identity() * (p.blob_sigma * p.blob_sigma);
  bool planar = false;
  Vec3 normal = Vec3::Zero();
  if (s.count >= std::max<uint32_t>(3, p.min_gaussian_points)) {
    const Eigen::SelfAdjointEigenSolver<Mat3> es = Eigen3(s.Covariance());
    Vec3 ev = es.eigenvalues();  // ascending
    const double mx = ev[2];
    if (mx > 0.0 && std::isfinite(mx)) {
      planar = ev[0] <= p.planar_ratio * ev[1] && ev[1] >= p.planar_ratio * ev[2];
      normal = es.eigenvectors().col(0);
      for (int i = 0; i < 3; ++i) ev[i] = std::max(ev[i], p.eigenvalue_floor_ratio * mx);
      cov = es.eigenvectors() * ev.asDiagonal() * es.eigenvectors().transpose();
    }
  }
  cov += Mat3::Identity() * (p.sigma_floor_m * p.sigma_floor_m);
  const Mat3 a = cov.inverse();
  if (!a.allFinite() || !mean.allFinite()) return out;
  for (int i = 0; i < 3; ++i) out.mean[i] = static_cast<float>(mean[i]);
  out.a[0] = static_cast<float>(a(0, 0));
  out.a[1] = static_cast<float>(a(0, 1));
  out.a[2] = static_cast<float>(a(0, 2));
  out.a[3] = static_cast<float>(a(1, 1));
  out.a[4] = static_cast<float>(a(1, 2));
  out.a[5] = static_cast<float>(a(2, 2));
  for (int i = 0; i < 3; ++i) out.normal[i] = static_cast<float>(normal[i]);
  out.planar = planar ? 1 : 0;
  out.valid = 1;
  return out;
}

/// A surface test that only cares about the distance across the surface: the covariance of `s`
/// with its two larger eigenvalues raised to at least in_plane_sigma² (a surface part seen in a
/// few scans covers little of its voxel, but it continues across it), plus sigma_floor², inverted.
/// Returns false when s has fewer than 3 points, or (min_extent > 0) when its points do not span
/// a surface: second eigenvalue below min_extent² (a ring segment is a line, its "across"
/// direction would be arbitrary).
/// `across_var`, when given, receives the smallest eigenvalue of the covariance (the surface's
/// own thickness², before any floor).
inline bool AcrossSurfaceInverse(const VoxelStats& s, double in_plane_sigma, double sigma_floor_m, Vec3* mean, Mat3* a,
                                 double min_extent = 0.0, double* across_var = nullptr) {
  if (s.count < 3) return false;
  const Eigen::SelfAdjointEigenSolver<Mat3> es = Eigen3(s.Covariance());
  Vec3 ev = es.eigenvalues();
  if (!ev.allFinite()) return false;
  if (across_var) *across_var = std::max(ev[0], 0.0);
  if (min_extent > 0.0 && ev[1] < min_extent * min_extent) return false;
  ev[0] = std::max(ev[0], 0.0);
  for (int i = 1; i < 3; ++i) ev[i] = std::max(ev[i], in_plane_sigma * in_plane_sigma);
  ev += Vec3::Constant(sigma_floor_m * sigma_floor_m);
  *a = es.eigenvectors() * ev.cwiseInverse().asDiagonal() * es.eigenvectors().transpose();
  *mean = s.Mean();
  return a->allFinite() && mean->allFinite();
}

/// The plane normal of `s` if its points are planar (see SurfaceParams::planar_ratio).
inline bool PlaneNormal(const VoxelStats& s, double planar_ratio, Vec3* normal) {
  if (s.count < 3) return false;
  const Eigen::SelfAdjointEigenSolver<Mat3> es = Eigen3(s.Covariance());
  const Vec3 ev = es.eigenvalues();
  if (!(ev[2] > 0.0) || !std::isfinite(ev[2])) return false;
  if (!(ev[0] <= planar_ratio * ev[1] && ev[1] >= planar_ratio * ev[2])) return false;
  *normal = es.eigenvectors().col(0);
  return true;
}

/// Parameter s ∈ [0, len] of the point of the segment start + s·u closest (Mahalanobis) to the mean.
inline double ClosestParam(const Vec3& start, const Vec3& u, const Mat3& a, double len) {
  const Vec3 au = a * u;
  const double qa = u.dot(au), qb = start.dot(au);
  return std::clamp(qa > 0.0 ? -qb / qa : 0.0, 0.0, std::max(0.0, len));
}

/// Smallest squared Mahalanobis distance to a Gaussian (inverse covariance `a`) along the segment
/// x(s) = start + s·u, s ∈ [0, len], where `start` is the segment's first point minus the mean.
inline double MinMahalanobisSq(const Vec3& start, const Vec3& u, const Mat3& a, double len) {
  const Vec3 au = a * u;
  const double qa = u.dot(au), qb = start.dot(au), qc = start.dot(a * start);
  double s = qa > 0.0 ? -qb / qa : 0.0;
  s = std::clamp(s, 0.0, std::max(0.0, len));
  return std::max(0.0, qc + 2.0 * qb * s + qa * s * s);
}

/// Smallest squared Mahalanobis distance (inverse covariance `a`, mean `mean`) over the box
/// [lo, hi]: a convex quadratic over a box, minimized by exact coordinate descent.
inline double MinMahalanobisSqInBox(const Vec3& mean, const Mat3& a, const Vec3& lo, const Vec3& hi) {
  Vec3 x = mean.cwiseMax(lo).cwiseMin(hi);
  for (int sweep = 0; sweep < 12; ++sweep) {
    for (int i = 0; i < 3; ++i) {
      if (!(a(i, i) > 0.0)) continue;
      double off = 0.0;
      for (int j = 0; j < 3; ++j)
        if (j != i) off += a(i, j) * (x[j] - mean[j]);
      x[i] = std::clamp(mean[i] - off / a(i, i), lo[i], hi[i]);
    }
  }
  const Vec3 d = x - mean;
  return d.dot(a * d);
}

/// Squared Mahalanobis distance of a point offset (point − mean).
inline double MahalanobisSq(const Vec3& d, const Mat3& a) { return d.dot(a * d); }

}  // namespace hdmap::core::internal
