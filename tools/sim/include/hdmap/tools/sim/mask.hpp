/// @file mask.hpp
/// @brief Ground-truth voxel change mask between the base and the changed world, and the
/// per-voxel observation counts a drive accumulates.
///
/// Voxels: cubes of `resolution` (default 0.5 m, the evidence resolution) in the world frame,
/// index (ix, iy, iz) = floor(x / res), floor(y / res), floor(z / res).
///
/// Occupancy: a voxel is *occupied* in a world when it contains part of that world's static
/// surface: the boundary of the union of all object solids, plus the terrain where no solid covers
/// it, above the terrain only. It is computed by sampling every surface at res / 4 (primitive
/// faces, the terrain) and dropping samples strictly inside another solid or below the terrain.
/// Around each change (its before/after boxes dilated by 2 voxels) the mask holds
///   added   = occupied in the changed world, not in the base world;
///   removed = occupied in the base world, not in the changed world.
/// A moved object has two region boxes (around its old and its new place), others one.
/// Each voxel belongs to one change (the first whose region holds it). A removed building also
/// exposes the terrain it stood on (added voxels of that change); an extension buries part of the
/// old facade (removed voxels of that change that no ray can see).
///
/// Observations (MaskObserver, filled while a drive is simulated): for an *added* voxel, the
/// number of returns of static surfaces inside it; for a *removed* voxel, the number of returns
/// whose ray crossed it before reaching its return voxel (i.e. evidence that it is empty). A
/// voxel with 0 observations was not observable from that drive (occluded or out of range).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <vector>

#include "hdmap/tools/sim/changes.hpp"

namespace hdmap::tools::sim {

enum class VoxelChange : uint8_t { kAdded = 1, kRemoved = 2 };

struct MaskVoxel {
  int32_t ix = 0, iy = 0, iz = 0;
  VoxelChange change = VoxelChange::kAdded;
  uint32_t change_id = 0;
  uint32_t observations = 0;
};

/// Per change: the mask region and its voxel statistics.
struct MaskRegion {
  uint32_t change_id = 0;
  std::vector<Aabb> boxes;  ///< world boxes in which occupancy was compared (1, or 2 for moved)
  uint32_t added_voxels = 0, removed_voxels = 0;
  uint32_t observed_added = 0, observed_removed = 0;  ///< with >= 1 observation (after a drive)
  Aabb added_bounds, removed_bounds;                  ///< world bounds of the added / removed voxels
};

/// The mask of one changed world; voxels sorted by (change_id, change, ix, iy, iz).
struct ChangeMask {
  double resolution_m = 0.5;
  std::vector<MaskVoxel> voxels;
  std::vector<MaskRegion> regions;  ///< one per change, in change order
};

/// Compares the two worlds around each change. Deterministic.
ChangeMask ComputeChangeMask(const World& base, const World& changed, const std::vector<ChangeRecord>& changes,
                             double resolution);

/// Voxel surface occupancy of a world inside `box` (sorted, unique voxel indices). Exposed for tests.
std::vector<Eigen::Vector3i> OccupiedVoxels(const World& world, const Aabb& box, double resolution);

/// Recomputes each region's observed_added / observed_removed from its voxels' observations.
void CountObserved(ChangeMask* mask);
/// The mask with added and removed swapped (to observe it from a drive of the other world).
ChangeMask WithKindsSwapped(ChangeMask mask);

/// Counts observations of a mask's voxels during a drive. Thread-safe (atomic counters); the
/// totals do not depend on the order of the calls.
class MaskObserver {
 public:
  explicit MaskObserver(const ChangeMask& mask);
  /// A static return at world point `hit` (noise-free) from a ray starting at `origin`.
  void Observe(const Vec3& origin, const Vec3& hit, bool static_hit);
  /// Region boxes within `range` of `p` (a per-frame prefilter for Observe).
  std::vector<uint32_t> RegionsNear(const Vec3& p, double range) const;
  /// Like Observe, restricted to the given region boxes (from RegionsNear).
  void Observe(const Vec3& origin, const Vec3& hit, bool static_hit, const std::vector<uint32_t>& regions);
  /// Writes the counts into the mask's voxels and region statistics.
  void Finish(ChangeMask* mask) const;
  /// The region boxes (one per Grid), for callers that prefilter rays themselves.
  size_t box_count() const { return grids_.size(); }
  const Aabb& box(size_t i) const { return grids_[i].box; }

 private:
  struct Grid {  // one per region box
    Eigen::Vector3i lo, dims;
    std::vector<uint8_t> flags;  // VoxelChange bits, 0 = not in the mask
    std::vector<int32_t> voxel;  // index into mask voxels, -1 = none
    Aabb box;
  };
  double res_;
  std::vector<Grid> grids_;
  std::unique_ptr<std::atomic<uint32_t>[]> counts_;
  size_t count_size_ = 0;
};

}  // namespace hdmap::tools::sim
