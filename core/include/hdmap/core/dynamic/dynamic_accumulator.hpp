/// @file dynamic_accumulator.hpp
/// @brief Dynamic-object removal by ray casting registered scans through a voxel grid over one
/// drive log: voxels hit in some scans and seen through in others are dynamic; their points are
/// removed before anything is merged into the map.
///
/// **Model.** Space is cut into voxels of `resolution` (default 0.5 m, the tiles' evidence
/// resolution; keys floor(p / res), map frame). Over the log, each voxel that ever held a point
/// gets a *surface*: the Gaussian of all the log's points in it (VoxelStats, relative to the voxel
/// centre; covariance regularized like NDT plus an isotropic `sigma_floor`; fewer than
/// `min_gaussian_points` points: a blob of `sparse_sigma`). Each scan then contributes, per voxel,
/// at most one **hit** (a downsampled ray ended in it: DownsampleRays, one ray per end voxel per
/// scan) and at most one **miss** (a ray of this scan crossed the voxel's surface: the smallest
/// Mahalanobis distance between the ray segment inside the voxel and the Gaussian is ≤
/// `crossing_sigma`). Counts are per scan, so hits and misses compare ("seen occupied in h
/// scans, seen through in m scans"). Rules that keep static surfaces static:
///  - a voxel hit by a scan gets no miss from that scan (OctoMap's "occupied wins"), so thin
///    objects (poles, fences) sharing a voxel with free space are not seen through; the same
///    across voxel borders: a ray passing within `hit_clearance` of a hit of the same scan in a
///    neighbouring voxel records no miss (a pole split between two voxels);
///  - the end voxel and the `skip_voxels_before_hit` voxels before it never get misses;
///  - grazing tolerance: a ray meets its end surface at incidence α (between the ray and the end
///    voxel's plane, or the plane of its 3×3×3 neighbourhood); for the last surface_margin / sin α
///    metres before its end (at least surface_margin, at most `max_grazing_skip`) the ray runs
///    within `surface_margin` of that plane and records no misses. This keeps long, shallow rays
///    over the road from eroding the road;
///  - a miss needs the ray to cross the voxel's *Gaussian*, not its box: a ray passing a few
///    centimetres above the road's plane inside a road voxel is no miss; and a ray crossing a
///    planar surface at less than `min_incidence_deg` gives only a *grazing* miss (edge-on,
///    "crossed" and "passed just above" cannot be told apart), which never seeds.
///
/// **Classification.** A voxel is **dynamic** when misses ≥ `min_misses` and misses ≥
/// `min_miss_ratio` · (hits + misses). **Mixed voxels** hold a persistent surface and a transient
/// one (the road under a passing car, the pavement under a pedestrian's feet): they are hit in at
/// least `persistent_hit_share` of the scans that observed them, and in at least
/// `min_mixed_scans` scans that hit them (and in at least `min_mixed_share` of their hits) a ray
/// also crossed the voxel clear of that scan's own surface there (further than
/// `static_part_sigma` across it): a *co-miss*. The crossing test for a co-miss is looser
/// (`co_miss_crossing_sigma`) than for a miss: a voxel's Gaussian is dominated by its persistent
/// surface (the road), so the transient part (the lowest decimetres of a pedestrian standing on
/// it) lies several of its σ away, and a ray through where the feet were only passes "near" it.
/// The points of the co-miss scans in the voxel, from the scans whose own points there form a
/// thin surface (across σ ≤ `part_max_sigma`; a scan that still held the feet does not), are its
/// *persistent part* (what stayed while the rest was seen through); a mixed voxel is judged point
/// by point: points within `static_part_sigma` across the persistent part are static, the others
/// dynamic. Then hysteresis: voxels touching a
/// dynamic one (26-neighbourhood), not persistent, with weaker evidence (misses + grazing misses
/// ≥ `grow_min_misses`, share ≥ `grow_min_miss_ratio`) join it, for `grow_iterations` rounds
/// (object borders are seen through less often than their cores).
///
/// **Passes.** Surfaces must be complete before misses are judged, so the log is streamed in
/// three phases, each frame by frame with bounded memory:
///  1. `AddSurfaceScan` for every frame (cheap: O(1) per point, no ray casting). Designed to ride
///     along the registration pass: call it as each frame is registered and accepted;
///  2. `AddRayScan` for every frame (ray casting; the first call freezes the surfaces);
///     then `Classify()` gives an immutable DynamicMap;
///  3. per frame, `DynamicMap::RemoveDynamic` (or `DynamicMask`) before merging.
/// Phases 2 and 3 are the two reads of the log that issue 7 describes. Feed the same frames
/// (the same accepted set, same points) to phases 1 and 2. Counts are sums, so the result does
/// not depend on the order of the frames within a phase.
///
/// **Memory**: one record per surface voxel of the log (~100 B in phase 1, ~200 B in phase 2,
/// measured 12 MB for 32.6k voxels of a 30 m drive with its scratch; free space costs nothing),
/// plus one scan of scratch. MemoryBytes() reports it. A long log can be cut into segments.
///
/// **Threading and determinism**: rays are cast in fixed chunks on a TBB arena of `num_threads`;
/// misses are sets per scan, merged in chunk order, so results are identical for any thread
/// count. Surface accumulation is sequential in point order. An accumulator is not thread-safe;
/// a DynamicMap is immutable and its const methods may run concurrently.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/geometry/ray_traversal.hpp"
#include "hdmap/core/ndt/voxel_stats.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::core {

struct DynamicConfig {
  double resolution_m = 0.5;  ///< voxel edge (m); the tiles' evidence resolution
  double min_range_m = 1.0;   ///< points closer to the sensor are ignored (m): the ego vehicle
  double max_range_m = 80.0;  ///< beyond: no surface, no hit; the ray is truncated here (m)

  // Surfaces (phase 1 → one Gaussian per voxel).
  double eigenvalue_floor_ratio = 0.01;  ///< covariance eigenvalues floored at ratio × largest (as NDT)
  double sigma_floor_m = 0.03;           ///< isotropic σ added to every surface (m): range noise + registration error
  uint32_t min_gaussian_points = 3;      ///< fewer points: an isotropic blob of σ = sparse_sigma at the centroid
  double sparse_sigma_m = 0.05;          ///< σ of a sparse voxel's blob (m), before sigma_floor is added
  double planar_ratio = 0.1;  ///< λmin ≤ ratio·λmid and λmid ≥ ratio·λmax: planar, with normal = λmin's vector

  // Miss evidence (phase 2).
  double crossing_sigma = 1.5;          ///< a ray crosses a surface within this Mahalanobis distance
  double co_miss_crossing_sigma = 7.0;  ///< the same for co-misses (a voxel this scan hit), at least crossing_sigma
  int skip_voxels_before_hit = 0;       ///< voxels just before the end voxel that never get misses
  double surface_margin_m = 0.15;       ///< grazing tolerance (m): see the file comment
  double max_grazing_skip_m = 10.0;     ///< cap on the grazing skip length (m)
  /// Rays crossing a planar surface (own or neighbourhood plane) at less than this angle to the
  /// plane (deg) give only a *grazing* miss: within registration tolerance of a surface seen
  /// edge-on, "crossed" and "passed just above" cannot be told apart. Grazing misses never seed
  /// a dynamic voxel; they count for hysteresis growth only (a car's roof next to its sides).
  double min_incidence_deg = 6.0;
  /// A ray passing within this distance (m) of a point the same scan hit in a neighbouring voxel
  /// records no miss there (occupied wins, across voxel borders: a pole split between two voxels).
  double hit_clearance_m = 0.25;

  // Classification.
  uint32_t min_misses = 2;           ///< a dynamic voxel was seen through in at least this many scans ...
  double min_miss_ratio = 0.5;       ///< ... and in at least this share of the scans that observed it
  uint32_t grow_min_misses = 1;      ///< hysteresis: a neighbour of a dynamic voxel joins with this many misses
                                     ///< (grazing ones included) ...
  double grow_min_miss_ratio = 0.2;  ///< ... and this miss share (grazing ones included)
  int grow_iterations = 2;           ///< rounds of hysteresis growth (0 = none)
  /// A voxel hit in at least this share of the scans that saw it (hits / (hits + misses)) is
  /// *persistent*: with co-misses it is mixed, and hysteresis never grows into it.
  double persistent_hit_share = 0.6;
  /// Co-misses that make a persistent voxel mixed (judged point by point): a single stray co-miss
  /// would make a static voxel mixed, its persistent part describing only what that scan saw.
  uint32_t min_mixed_scans = 3;
  /// ... and their least share of the voxel's hits (co-misses / hits). Off by default: higher
  /// values keep more static points but let unchanged drives confirm a changed drive's regions
  /// (the three-log pipeline test).
  double min_mixed_share = 0.0;
  double static_part_sigma = 2.5;  ///< in a mixed voxel, points within this Mahalanobis distance of
                                   ///< its persistent part are static
  /// A co-miss scan's points in a voxel join its persistent part only when they lie on a thin
  /// surface: across-surface σ at most this (m). A scan that still held the transient object in
  /// the voxel (a foot on the pavement) must not teach the voxel that the object is persistent.
  double part_max_sigma_m = 0.05;

  int num_threads = 1;  ///< TBB threads for ray casting (0 = all cores); results do not depend on it

  /// OK when every field is in range (positive sizes, ratios in [0, 1], ...).
  Status Validate() const;
};

/// What one AddRayScan call did.
struct DynamicScanStats {
  size_t points = 0;              ///< finite input points
  size_t rays = 0;                ///< downsampled rays, truncated ones included
  size_t truncated_rays = 0;      ///< rays of points beyond max_range
  size_t hit_voxels = 0;          ///< end voxels counted as hits
  size_t unknown_end_voxels = 0;  ///< end voxels without a phase-1 surface (phase inputs differed)
  size_t voxels_traversed = 0;    ///< voxel steps over all rays
  size_t miss_voxels = 0;         ///< voxels that received a miss from this scan
  size_t grazing_voxels = 0;      ///< voxels that received only a grazing miss from this scan
  size_t co_miss_voxels = 0;      ///< voxels hit by this scan that also received a co-miss
};

/// One voxel of the classification.
struct DynamicVoxel {
  VoxelKey key = VoxelKey::Zero();
  uint32_t hits = 0;            ///< scans whose rays ended in the voxel
  uint32_t misses = 0;          ///< scans whose rays crossed its surface
  uint32_t grazing_misses = 0;  ///< further scans whose rays crossed it only at a shallow angle
  /// Scans that hit the voxel *and* had a ray cross its surface clear of that scan's own surface
  /// there: part of the voxel persists while another part is seen through (a road voxel a car
  /// drove through).
  uint32_t co_misses = 0;
  int64_t last_observed_ns = 0;
  bool dynamic = false;
  /// Mixed voxel (see the file comment): its points are judged one by one, static when within
  /// static_part_sigma across its persistent part, dynamic otherwise.
  bool point_level = false;
  bool grown = false;  ///< dynamic by hysteresis growth only (not a seed, not mixed)
};

struct DynamicMapStats {
  size_t voxels = 0;          ///< surface voxels
  size_t dynamic_voxels = 0;  ///< of which dynamic (seeds + grown)
  size_t grown_voxels = 0;    ///< dynamic by hysteresis only
  size_t mixed_voxels = 0;    ///< of the dynamic ones, judged point by point
  size_t surface_scans = 0;   ///< AddSurfaceScan calls
  size_t ray_scans = 0;       ///< AddRayScan calls
};

/// The immutable result of a log's dynamic classification. Cheap to copy (shared state).
class DynamicMap {
 public:
  struct Impl;
  double resolution() const;
  /// Is p (map frame) inside a dynamic voxel? Points outside every surface voxel are static.
  bool IsDynamic(const Vec3& p) const;
  /// 1 for points in dynamic voxels, 0 otherwise (non-finite points: 0), in input order.
  std::vector<uint8_t> DynamicMask(const Points& map_points) const;
  /// The points not in dynamic voxels, in input order; the others go to `removed` if given.
  /// Non-finite points are dropped from both.
  Points RemoveDynamic(const Points& map_points, Points* removed = nullptr) const;
  /// The record of the surface voxel containing p, or nullptr (no surface there, non-finite p).
  /// Valid while this map (or a copy) lives.
  const DynamicVoxel* Find(const Vec3& p) const;
  /// Every surface voxel, sorted by key.
  std::vector<DynamicVoxel> SortedVoxels() const;
  /// Centres (map frame) of the static voxels, sorted by key.
  Points StaticVoxelCentres() const;
  const DynamicMapStats& stats() const;

 private:
  friend class DynamicAccumulator;
  explicit DynamicMap(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

/// Accumulates one log's surfaces and hit/miss evidence (see the file comment for the phases).
class DynamicAccumulator {
 public:
  struct Impl;
  /// Errors: INVALID_ARGUMENT for a bad config.
  static Result<DynamicAccumulator> Create(const DynamicConfig& config);
  ~DynamicAccumulator();
  DynamicAccumulator(DynamicAccumulator&&) noexcept;
  DynamicAccumulator& operator=(DynamicAccumulator&&) noexcept;

  /// Phase 1: adds a registered scan (map frame) seen from `sensor_origin` (map frame) to the
  /// surfaces. Errors: INVALID_ARGUMENT for a non-finite origin; FAILED_PRECONDITION once
  /// phase 2 has begun.
  Status AddSurfaceScan(const Points& map_points, const Vec3& sensor_origin);
  /// Phase 2: casts the scan's rays and records hits and misses (`stamp_ns`: the scan's time,
  /// kept as last_observed). The first call freezes the surfaces. Errors: INVALID_ARGUMENT for a
  /// non-finite origin.
  Result<DynamicScanStats> AddRayScan(const Points& map_points, const Vec3& sensor_origin, int64_t stamp_ns);
  /// Classifies the voxels from the evidence so far (usually after the last AddRayScan). Freezes
  /// the surfaces if phase 2 never ran (then nothing is dynamic).
  DynamicMap Classify();

  const DynamicConfig& config() const;
  size_t NumVoxels() const;
  /// Approximate heap bytes held (grid, records, scratch).
  size_t MemoryBytes() const;

 private:
  explicit DynamicAccumulator(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hdmap::core
