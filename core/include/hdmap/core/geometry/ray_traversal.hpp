/// @file ray_traversal.hpp
/// @brief Voxel ray traversal (3D DDA) and per-scan ray downsampling: the ray-casting building
/// blocks of dynamic removal, change detection and the map builder's evidence layer.
///
/// Voxels have edge `resolution` (m) and are keyed globally as everywhere in hdmap:
/// key = floor(p / resolution), voxel (i,j,k) spans [i,i+1)·res × [j,j+1)·res × [k,k+1)·res.
/// All positions are map-frame metres, in double, at any distance from the frame origin (the
/// traversal works on offsets from the ray start, so UTM-scale coordinates keep their precision).
///
/// `TraverseVoxels` is Amanatides & Woo's "A Fast Voxel Traversal Algorithm for Ray Tracing"
/// (1987): it visits exactly the voxels the segment passes through, in order, each with the
/// distances at which the segment enters and leaves it. Header-only (the visitor is inlined).
///
/// `DownsampleRays` turns one registered scan into at most one ray per end voxel: the ray goes
/// from the sensor origin to the centroid of the scan's points in that voxel. Near the sensor a
/// 64-beam scan puts tens of points into one 0.5 m voxel, so this cuts the rays several-fold
/// where they are densest, while every observed voxel keeps a ray. Points closer than `min_range`
/// (the ego vehicle) are dropped; points beyond `max_range` give a truncated ray that ends at
/// max_range without a hit (the space up to there was still seen free, as OctoMap's maxrange).
/// Deterministic: output sorted by end-voxel key.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/geometry/voxel_key.hpp"
#include "hdmap/core/ndt/voxel_stats.hpp"

namespace hdmap::core {

/// Visits every voxel the segment `from` → `to` passes through, in order from `from`'s voxel to
/// `to`'s voxel, calling `visit(const VoxelKey& key, double t_in, double t_out)` where t is the
/// distance (m) from `from` along the segment (0 ≤ t_in ≤ t_out ≤ |to − from|). `visit` returns
/// false to stop early. Returns the number of voxels visited; 0 for non-finite input, a bad
/// resolution or coordinates outside ±kMaxVoxelKeyMagnitude voxels. A zero-length segment visits
/// its one voxel with t_in = t_out = 0.
template <typename Visit>
size_t TraverseVoxels(const Vec3& from, const Vec3& to, double resolution, Visit&& visit) {
  if (!from.allFinite() || !to.allFinite() || !(resolution > 0.0) || !std::isfinite(resolution)) return 0;
  const Vec3 a = from / resolution, b = to / resolution;
  if (a.cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude || b.cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) return 0;
  VoxelKey key = KeyOfPoint(from, resolution);
  const VoxelKey end = KeyOfPoint(to, resolution);
  const Vec3 d = to - from;
  const double length = d.norm();
  if (length == 0.0 || key == end) {
    visit(static_cast<const VoxelKey&>(key), 0.0, length);
    return 1;
  }
  const Vec3 u = d / length;
  int step[3];
  double t_max[3], t_delta[3];
  constexpr double kInf = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i) {
    if (u[i] > 0.0) {
      step[i] = 1;
      // Boundary offset computed relative to `from` (both terms near the same magnitude).
      t_max[i] = ((static_cast<double>(key[i]) + 1.0) * resolution - from[i]) / u[i];
      t_delta[i] = resolution / u[i];
    } else if (u[i] < 0.0) {
      step[i] = -1;
      t_max[i] = (static_cast<double>(key[i]) * resolution - from[i]) / u[i];
      t_delta[i] = -resolution / u[i];
    } else {
      step[i] = 0;
      t_max[i] = kInf;
      t_delta[i] = kInf;
    }
  }
  // In exact arithmetic the walk takes |end − key|₁ steps; the cap guards against rounding.
  const size_t max_steps =
      static_cast<size_t>(std::abs(end.x() - key.x()) + std::abs(end.y() - key.y()) + std::abs(end.z() - key.z())) + 1;
  double t = 0.0;
  size_t visited = 0;
  for (;;) {
    int axis = 0;
    if (t_max[1] < t_max[axis]) axis = 1;
    if (t_max[2] < t_max[axis]) axis = 2;
    const bool last = key == end || visited >= max_steps || t_max[axis] >= length;
    const double t_out = last ? length : t_max[axis];
    ++visited;
    if (!visit(static_cast<const VoxelKey&>(key), t, std::max(t, t_out)) || last) break;
    t = t_max[axis];
    key[axis] += step[axis];
    t_max[axis] += t_delta[axis];
  }
  return visited;
}

/// A voxel of a ray walk that holds a record: `value` is what the lookup returned (≥ 0), `step`
/// its position in the walk (0 = the start voxel), t_in / t_out as in TraverseVoxels.
struct OccupiedStep {
  VoxelKey key;
  int32_t value;
  uint32_t step;
  double t_in, t_out;
};

/// Walks `from` → `to` as TraverseVoxels does and keeps, in walk order, only the voxels where
/// `lookup(const VoxelKey&) -> int32_t` returns ≥ 0 (into `out`, cleared first). Returns the
/// number of voxels walked. Most voxels a ray crosses are empty space (94 % on the simulated
/// suite), so the caller's per-voxel work, and the buffer, cover only the rest.
template <typename Lookup>
size_t CollectOccupiedSteps(const Vec3& from, const Vec3& to, double resolution, Lookup&& lookup,
                            std::vector<OccupiedStep>* out) {
  out->clear();
  uint32_t step = 0;
  return TraverseVoxels(from, to, resolution, [&](const VoxelKey& k, double t_in, double t_out) {
    const int32_t v = lookup(k);
    if (v >= 0) out->push_back({k, v, step, t_in, t_out});
    ++step;
    return true;
  });
}

/// One downsampled ray of a scan (map frame).
struct ScanRay {
  Vec3 target = Vec3::Zero();  ///< centroid of the scan's points in the end voxel (truncated: on the max_range sphere)
  VoxelKey end_key = VoxelKey::Zero();  ///< the end voxel (holds `target` up to rounding at its faces)
  double length = 0.0;                  ///< |target − origin| (m)
  uint32_t points = 0;                  ///< scan points this ray stands for
  bool truncated = false;               ///< the points lay beyond max_range: no hit at the end
  VoxelStats stats;                     ///< those points, relative to the centre of end_key
};

/// Ray downsampling parameters.
struct RaySamplingConfig {
  double resolution_m = 0.5;  ///< end-voxel edge (m): one ray per end voxel per scan
  double min_range_m = 1.0;   ///< points closer to the sensor are dropped (m): the ego vehicle
  double max_range_m = 80.0;  ///< points beyond give truncated rays ending at this range (m)
};

/// One ray per end voxel of a scan given in the map frame, cast from `origin` (the sensor's
/// position in the map frame). Non-finite points are dropped. Sorted by end_key (per key: the
/// ray of in-range points first, then the truncated one). Empty for a non-finite origin, a bad
/// config or a scan of 2^31 points or more.
std::vector<ScanRay> DownsampleRays(const Points& map_points, const Vec3& origin, const RaySamplingConfig& config);

/// Reusable buffers for DownsampleRays (per caller; a 100k-point scan needs a few MB, which
/// would otherwise be allocated and page-faulted in on every scan).
struct RayScratch {
  std::vector<std::array<int32_t, 4>> entries;  ///< key x y z, point index << 1 | truncated
  std::vector<std::array<int32_t, 4>> sorted;   ///< entries, sorted (swapped with entries)
  std::vector<uint64_t> packed, packed_tmp;     ///< radix sort keys
  std::vector<uint32_t> order, order_tmp;       ///< radix sort permutation
};
/// As DownsampleRays, into `out` (cleared first), reusing the capacity of `out` and `scratch`.
void DownsampleRays(const Points& map_points, const Vec3& origin, const RaySamplingConfig& config,
                    std::vector<ScanRay>* out, RayScratch* scratch);

}  // namespace hdmap::core
