/// @file frame_evidence.hpp
/// @brief FrameEvidence: one frame's observations for the evidence layer of a map being built
/// (tile.hpp, EvidenceCell), from the frame's points and the sensor's position alone: no map is
/// needed, so it is the rule of `hdmapctl map build`. (A worker's evidence is relative to the map
/// it registers against, the change detector's ChangeMask::EvidenceDelta.)
///
/// Per frame and evidence cell at most one *hit* (a point given falls in the cell; the caller
/// range-gates the points) and at most one *miss* (a ray of the frame passed through the cell and
/// the frame has no hit within `hit_clearance_cells` of it, Chebyshev: rays skimming the frame's
/// own surfaces, silhouette edges, the ground ahead). Rays: one per end cell (DownsampleRays),
/// truncated at `max_range_m`; a truncated ray gives misses up to its end; otherwise the end cell
/// and the `skip_cells` cells before it get no miss (a ray meeting a surface at a grazing angle
/// runs through the surface's own cells). Every observation carries the frame's time.
///
/// Units: metres. Deterministic. Not thread-safe (scratch buffers of a few MB are reused).
#pragma once

#include <cstdint>
#include <vector>

#include "hdmap/core/geometry/ray_traversal.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::core {

struct FrameEvidenceConfig {
  double resolution_m = 0.5;    ///< evidence cell edge (TileConfig::evidence_resolution)
  double min_range_m = 0.0;     ///< points closer to the sensor cast no ray
  double max_range_m = 60.0;    ///< rays are truncated here; at most 300 cells
  int skip_cells = 1;           ///< cells before a ray's end cell with no miss, [0, 1000]
  int hit_clearance_cells = 1;  ///< no miss this close to a hit (Chebyshev cells), [0, 3]
};

/// What one frame gave (FrameEvidence::Observe).
struct FrameObservations {
  std::vector<KeyedEvidence> cells;  ///< the hits (sorted by key), then the misses (in ray order)
  size_t hits = 0;                   ///< the first `hits` of `cells`
  size_t rays = 0;                   ///< rays cast
};

class FrameEvidence {
 public:
  /// INVALID_ARGUMENT for a setting outside the ranges above.
  static Status Validate(const FrameEvidenceConfig& config);
  /// Validate, then the rule with its scratch (a bit cube of ±max_range_m around the sensor).
  static Result<FrameEvidence> Create(const FrameEvidenceConfig& config);

  /// The frame's observations; `map_points` in the map frame, `origin` the sensor's position.
  /// Points with a non-finite or out-of-range coordinate are ignored. INVALID_ARGUMENT when the
  /// sensor position is not finite or out of the voxel key range.
  Result<FrameObservations> Observe(const Points& map_points, const Vec3& origin, int64_t stamp_ns);

 private:
  explicit FrameEvidence(const FrameEvidenceConfig& config);
  FrameEvidenceConfig config_;
  int64_t half_ = 0;  // the bit cube spans ±half_ cells around the sensor's cell
  std::vector<uint64_t> hit_bits_, miss_bits_;
  std::vector<ScanRay> rays_;
  RayScratch ray_scratch_;
  std::vector<VoxelKey> ray_cells_, hit_keys_, miss_keys_;
};

}  // namespace hdmap::core
