/// @file voxel_key.hpp
/// @brief Integer voxel keys, as everywhere in hdmap: key = floor(p / resolution), voxel
/// (i,j,k) spans [i,i+1)·res × [j,j+1)·res × [k,k+1)·res (map-frame metres); their centres and
/// their one sort order. Header-only, inlined in per-point loops.
#pragma once

#include <cmath>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"

namespace hdmap::core {

/// Integer voxel coordinates at some resolution.
using VoxelKey = Eigen::Vector3i;

/// Voxel key of p at `resolution` (no range check; callers keep |p / res| < 2^31).
[[gnu::always_inline]] inline VoxelKey KeyOfPoint(const Vec3& p, double resolution) {
  return VoxelKey(FloorTo<int>(p.x() / resolution), FloorTo<int>(p.y() / resolution), FloorTo<int>(p.z() / resolution));
}

/// Keys further than this from the origin (in voxels) are rejected (int32 keys, OpenVDB coords).
inline constexpr double kMaxVoxelKeyMagnitude = 1.0e9;

/// KeyOfPoint with its range check: false (key untouched) for a non-finite p or |p / res| beyond
/// kMaxVoxelKeyMagnitude on some axis. One division per axis serves both (the same quotients
/// KeyOfPoint computes, so the same key); per-point loops called the two separately.
[[gnu::always_inline]] inline bool CheckedKeyOfPoint(const Vec3& p, double resolution, VoxelKey* key) {
  const Vec3 q = p / resolution;
  if (!q.allFinite() || q.cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) return false;
  *key = VoxelKey(FloorTo<int>(q.x()), FloorTo<int>(q.y()), FloorTo<int>(q.z()));
  return true;
}

/// Centre of a voxel (map frame, m).
inline Vec3 VoxelCentre(const VoxelKey& k, double resolution) {
  // Spelled per axis: GCC kept the Eigen expression's assignment loop out of line (a call per
  // voxel in the ray loops, perf). Same operations, same values.
  return Vec3((static_cast<double>(k.x()) + 0.5) * resolution, (static_cast<double>(k.y()) + 0.5) * resolution,
              (static_cast<double>(k.z()) + 0.5) * resolution);
}

/// Strict weak order on voxel keys (x, then y, then z): the sort order of every keyed output.
inline bool VoxelKeyLess(const VoxelKey& a, const VoxelKey& b) {
  if (a.x() != b.x()) return a.x() < b.x();
  if (a.y() != b.y()) return a.y() < b.y();
  return a.z() < b.z();
}

}  // namespace hdmap::core
