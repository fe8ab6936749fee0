/// @file ndt_map.hpp
/// @brief An immutable NDT voxel map at one resolution, backed by an OpenVDB index grid.
///
/// Each voxel of edge `resolution` with at least `min_points` points becomes a cell holding the
/// mean and the regularized covariance (and its inverse) of its points. Cells live in one packed
/// array; an OpenVDB Int32 grid maps voxel keys to cell indices (sparse: only occupied voxels cost
/// memory; a cached ValueAccessor lookup costs a few ns), so there is no kd-tree.
///
/// Build a map from points (`Build`) or from voxel statistics (`FromStats`, the tile path). The
/// map is immutable and cheap to copy (shared state); all const methods are thread-safe.
/// OpenVDB stays out of this header (pimpl).
///
/// Frames: points and means are in the map frame, in double, at any distance from its origin
/// (statistics are accumulated relative to each voxel's centre).
#pragma once

#include <memory>
#include <span>
#include <utility>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/ndt/voxel_stats.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::core {

struct NdtMapConfig {
  double resolution_m = 1.0;             ///< voxel edge (m), > 0
  uint32_t min_points = 6;               ///< fewer points than this: the voxel is not a cell (PCL: 6)
  double eigenvalue_floor_ratio = 0.01;  ///< covariance eigenvalues floored at ratio × largest
  double thin_ratio = 0.1;  ///< eigen-directions below ratio × largest count as constrained (NdtCell::constraint)
};

/// One usable NDT cell (derived from VoxelStats).
struct NdtCell {
  VoxelKey key;
  Vec3 mean;     ///< map frame (m)
  Mat3 cov;      ///< regularized covariance (m²)
  Mat3 inv_cov;  ///< its inverse (1/m²)
  /// Σ e·eᵀ over the covariance's thin directions (eigenvalue ≤ thin_ratio × largest): a plane
  /// contributes its normal, a pole its two cross directions, a blob nothing. Used to tell which
  /// directions the geometry constrains (degeneracy), independent of the eigenvalue floor.
  Mat3 constraint = Mat3::Zero();
  uint64_t count = 0;
};

/// Voxel statistics with the key of the voxel they belong to. `stats` is relative to the voxel's
/// centre ((key + 0.5) · resolution in the map frame).
struct KeyedStats {
  VoxelKey key;
  VoxelStats stats;
};

class NdtMap {
 public:
  struct Impl;

  /// Builds the map from map-frame points. Non-finite points are ignored.
  /// Errors: INVALID_ARGUMENT for a bad config or when no voxel reaches min_points.
  static Result<NdtMap> Build(const Points& points, const NdtMapConfig& config);
  /// Builds the map from per-voxel statistics (keys may repeat: they are merged).
  static Result<NdtMap> FromStats(std::span<const KeyedStats> stats, const NdtMapConfig& config);
  /// Accumulates map-frame points into per-voxel statistics (sorted by key, relative to centres).
  static std::vector<KeyedStats> Accumulate(const Points& points, double resolution);

  double resolution() const;
  const NdtMapConfig& config() const;
  size_t size() const;
  const std::vector<NdtCell>& cells() const;
  /// Index into cells() of the cell containing p (map frame), or -1.
  int Find(const Vec3& p) const;
  /// Voxel key containing p.
  VoxelKey KeyOf(const Vec3& p) const;
  /// Axis-aligned bounds of the cell means (map frame).
  std::pair<Vec3, Vec3> Bounds() const;

  const Impl& impl() const { return *impl_; }

 private:
  explicit NdtMap(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

/// A target at several resolutions (coarse to fine) for multi-resolution alignment.
class NdtPyramid {
 public:
  /// Builds one NdtMap per resolution from the same points; resolutions are sorted coarse→fine.
  static Result<NdtPyramid> Build(const Points& points, std::vector<double> resolutions, const NdtMapConfig& base = {});
  explicit NdtPyramid(std::vector<NdtMap> levels) : levels_(std::move(levels)) {}
  const std::vector<NdtMap>& levels() const { return levels_; }
  const NdtMap& finest() const { return levels_.back(); }

 private:
  std::vector<NdtMap> levels_;
};

}  // namespace hdmap::core
