/// @file change_accumulator.hpp
/// @brief Change masks: per evidence cell (the tiles' evidence resolution, default 0.5 m), one
/// drive log's static evidence compared with the map: *added*, *removed* or *changed* surface.
///
/// **Inputs**, streamed frame by frame (`AddFrame`): a registered frame's *static* points (after
/// dynamic removal, DynamicMap::RemoveDynamic), map frame; the sensor origin (map frame); the
/// frame's registration quality. The map comes as tiles (`AddMapTile`): the finest NDT layer
/// (Gaussians, default 1.0 m) and the evidence layer (hits/misses at 0.5 m). Add every tile
/// within max_range of a frame before adding the frame (a missing map tile is an empty Tile, not
/// an absent one: points in tiles never added are ignored, never "added").
///
/// **Map model.** A map Gaussian is an NDT voxel with ≥ `map_min_points` points (covariance
/// regularized as NDT, plus `sigma_floor`² isotropic for range noise and registration error).
/// An evidence cell holds *map surface* when a Gaussian's `occupancy_sigma` ellipsoid reaches
/// into it, or when the map's evidence layer has hits there (hits > 0 and hits ≥ misses).
/// The map *covers* a place when it has a Gaussian within `coverage_radius` (horizontal); NDT
/// voxels with a few points but no Gaussian are *unknown* (the map saw too little to judge).
///
/// **Evidence per frame** (each counted at most once per cell per frame):
///  - *hit*: the frame has static points in the cell;
///  - *unexplained*: most of those points are further than `explain_sigma` (Mahalanobis) from
///    every map Gaussian in the 3×3×3 NDT neighbourhood, in covered, known places, in a cell the
///    map's evidence layer does not know as surface (a 1 m Gaussian of a mixed voxel models its
///    surfaces too coarsely to reach every point of them: a car's corner beside a kerb), and the ray
///    to the cell did not pass through map surface the frame did not see (`ignore_disoccluded`:
///    a place seen only because a mapped surface in front of it is gone is new visibility, not
///    new surface: the facades and ground behind a removed building). Map surface in a cell the
///    map's own logs saw through (`removed_max_prior_miss_ratio`: traffic merged into the map)
///    hides nothing: it neither disoccludes nor is removed;
///  - *crossed*: a ray of the frame (downsampled, one per end cell) went through the cell's map
///    surface, outside the grazing zone before its own end (as dynamic removal), while the frame
///    neither hit the cell nor had points explained by that Gaussian (then the surface is still
///    there: a ray slipping past a pole beside it proves nothing), nor passed within
///    `hit_clearance` of the centroid of its own points in a neighbouring cell (the ray skims the
///    silhouette of a pole, pillar or car corner whose Gaussian reaches into the next cell). Only two shapes can be
///    seen through: planes (λmin ≤ plane_thin_ratio·λmid; the segment changes side inside the cell, or comes within
///    `crossing_sigma` of the plane in a cell while the ray crosses it before its grazing zone (a thin wall at a cell
///    boundary holds both cells), at least
///    `min_incidence_deg` to the plane, within `crossing_sigma` of the Gaussian where it crosses) and near-vertical
///    poles (λmid ≤ pole_thin_ratio·λmax, axis within `pole_max_tilt_deg` of vertical; the segment comes within
///    `crossing_sigma` of the core). Other Gaussians mix surfaces (the foot of a pole and the road, a box edge and the
///    ground behind it) and a ray passing them proves nothing. Cells of the evidence layer without a Gaussian are
///    crossed when a segment of at least half a cell goes through them (and so are the cells of
///    mixed Gaussians that the evidence layer knows as solid, by rays from within `mixed_max_range`:
///    `mixed_min_map_hits`, `mixed_max_map_miss_ratio`). Cells without map surface count
///    rays through them as *passed* (a cell exists once hit, or from SeedCells: seed the log's surface voxels and the
///    ledger's tracked cells so that passes count from the first frame on).
/// A cell is **observed** by hits + crossings (+ passes): the normalization of every ratio.
///
/// **Looks, not frames.** Every count above is also kept in *looks*: each frame weighs the
/// independent look at the scene it adds (`AddFrame`'s `looks`, from `FrameLooks`: the sensor
/// travel the frame stands for, in units of `look_spacing_m`). Frames from one place see the same
/// rays, so a 10 Hz log, a 2 Hz log and keyframes every few metres of the same drive give each
/// cell about the same looks, and every threshold and ratio below is in looks. Frame counts stay
/// in the mask for the evidence layer and for `min_support_frames`.
///
/// **Classification** (`Finish`), a change needs `min_support_looks` looks of support from at
/// least `min_support_frames` frames:
///  - *removed*: map surface, crossed in ≥ removed_min_ratio of its observations, and not seen
///    through already by the logs the map was built from (its evidence layer's miss share ≤
///    removed_max_prior_miss_ratio);
///  - *added*: no map surface, covered, unexplained in ≥ added_min_ratio of its observations;
///  - *changed*: map surface but unexplained points (as added), or a distribution mismatch: the
///    log's Gaussian of an NDT voxel and the map's are both planar and their normals differ by
///    more than `changed_normal_angle_deg` (its observed cells become changed).
/// Confidence = ratio × (1 − exp(−support_looks / min_support_looks)).
///
/// **Frame gating**: "the map is wrong here" must not be confused with "this frame is hard to
/// localize". A frame contributes nothing (no hits, no crossings) when it did not converge, is
/// degenerate, its registration covariance exceeds max_position_sigma / max_rotation_sigma (the
/// square roots of the largest eigenvalues of the translation and rotation blocks), its NVTL is
/// below min_nvtl, or fewer than min_explained_ratio of its tested points are explained by the
/// map (a misregistered frame disagrees with the map everywhere; a real change is local).
///
/// **Memory**: one record per map-surface cell of the added tiles and per cell the log hit
/// (~64 B), one per map NDT voxel (~150 B); measured 14 MB for the 4 tiles of a 120 m street.
/// Per frame: scratch of one frame. **Threading**: point tests and rays run in fixed chunks
/// on a TBB arena of `num_threads`; per-frame evidence is a set per cell, so results are
/// identical for any thread count. An accumulator is not thread-safe; a ChangeMask is immutable.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/core/ndt/voxel_stats.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::core {

enum class ChangeType : uint8_t { kNone = 0, kAdded = 1, kRemoved = 2, kChanged = 3 };
/// "none", "added", "removed", "changed".
const char* ChangeTypeName(ChangeType t);

/// A frame's registration quality (from the NDT Alignment, or the worker's own checks).
struct FrameQuality {
  bool converged = true;
  bool degenerate = false;
  Mat6 covariance = Mat6::Zero();  ///< tx ty tz rx ry rz (m², rad²), as Alignment::covariance
  double nvtl = 0.0;
};
FrameQuality FrameQualityFromAlignment(const Alignment& a);

/// Why a frame gave (or did not give) change evidence.
enum class FrameGate : uint8_t {
  kUsed = 0,
  kNotConverged,
  kDegenerate,
  kPositionUncertain,
  kRotationUncertain,
  kLowNvtl,
  kInconsistent,  ///< too few of its points agree with the map: likely misregistered
};
const char* FrameGateName(FrameGate g);
inline constexpr int kNumFrameGates = 7;

struct ChangeConfig {
  double resolution_m = 0.5;  ///< evidence cell edge (m): must equal the tiles' evidence_resolution
  int ndt_layer = -1;         ///< the tiles' NDT layer for the map Gaussians (-1: the finest)
  double min_range_m = 1.0;   ///< points closer to the sensor are ignored (m)
  /// Points further away are ignored (m), and rays end there. A sensor that looks at most 2° up
  /// sees the upper floors of a facade 20 m off the road only from 60 m and more (docs/change.md,
  /// section 2). 80 m = the worker's registration range.
  double max_range_m = 80.0;

  // Map model.
  uint32_t map_min_points = 6;           ///< NDT voxels with fewer points are "unknown", not surface
  double eigenvalue_floor_ratio = 0.01;  ///< as NDT
  double sigma_floor_m = 0.04;           ///< isotropic σ added to map Gaussians (m): noise + registration
  double occupancy_sigma = 1.5;          ///< a Gaussian holds surface in the cells its ellipsoid of this radius reaches
  /// Removable map surfaces: planes with λmin ≤ plane_thin_ratio·λmid (thickness σ below 22% of
  /// the in-plane σ: a mixture of two surfaces fits a thick "plane") ...
  double plane_thin_ratio = 0.05;
  double pole_thin_ratio = 0.2;     ///< ... and poles with λmid ≤ pole_thin_ratio·λmax ...
  double pole_max_tilt_deg = 20.0;  ///< ... whose axis is within this angle of vertical
  double coverage_radius_m = 2.0;   ///< the map covers places with a Gaussian this close, horizontally (m)

  // Evidence.
  double explain_sigma = 3.0;        ///< a point within this Mahalanobis distance of a map Gaussian is explained
  double crossing_sigma = 1.5;       ///< a ray crosses a map Gaussian within this Mahalanobis distance
  double min_incidence_deg = 6.0;    ///< shallower crossings are ignored (grazing)
  double surface_margin_m = 0.15;    ///< grazing zone before a ray's end: margin / sin(incidence) (m)
  double max_grazing_skip_m = 10.0;  ///< cap of that zone (m)
  /// Disocclusion: an unexplained hit whose ray crossed map surface on its way (the frame sees
  /// that place only because a surface the map has in front of it is gone: the ground and the
  /// facades behind a removed building) is new visibility, not new surface. It still counts as
  /// observed, never as unexplained. false: count it (an object added behind a removed one).
  bool ignore_disoccluded = true;
  /// A ray passing within this distance (m) of the centroid of the frame's own points in a
  /// neighbouring cell crosses nothing there: it skims the silhouette of a surface that is still
  /// there (a pole's or pillar's Gaussian reaching into the next cell). 0 disables.
  double hit_clearance_m = 0.4;
  /// Cells whose map Gaussian mixes surfaces (neither a thin plane nor a pole: a wall's foot,
  /// a corner, a roof edge) cannot be crossed through the Gaussian. They are crossed cell by cell
  /// instead when the map's own evidence layer saw the cell hit in at least this many mapping
  /// frames and never seen through, and the ray runs at least half a cell through it (maps without
  /// an evidence layer never qualify; 0 disables). Lower values let in the grazed edges of parked
  /// cars, fences and trees (docs/change.md, section 2).
  uint32_t mixed_min_map_hits = 10;
  /// ... and seen through in at most this share of them (misses / (hits + misses)): mapping rays
  /// graze a parked car's edges now and then. 0 = never seen through.
  double mixed_max_map_miss_ratio = 0.2;
  /// ... by a ray segment that starts within this distance of the sensor (m). Far rays run nearly
  /// level and pass through the empty upper part of a cell whose lower part holds a car roof or
  /// a wall top.
  double mixed_max_range_m = 40.0;

  // Frame gating.
  bool require_converged = true;
  bool reject_degenerate = true;
  double max_position_sigma_m = 0.10;     ///< m
  double max_rotation_sigma_rad = 0.005;  ///< rad (0.29°)
  double min_nvtl = 0.0;                  ///< 0 disables
  double min_explained_ratio = 0.5;       ///< of the frame's tested points
  uint32_t min_tested_points = 200;       ///< the ratio gate needs at least this many tested points

  // Looks (FrameLooks): a frame weighs the sensor travel it stands for, half the way to the frame
  // before plus half the way to the one after, in looks of this many metres ...
  double look_spacing_m = 1.0;
  double min_looks_per_frame = 0.05;  ///< ... at least this (a vehicle at a standstill) ...
  double max_looks_per_frame = 10.0;  ///< ... and at most this (a gap in the log is no evidence)

  // Classification.
  double min_support_looks = 3.0;   ///< looks supporting a change (3 m of travel) ...
  uint32_t min_support_frames = 2;  ///< ... from at least this many frames
  /// A cell with the looks and the ratio of a change from fewer frames (an object's edge seen by
  /// one keyframe) joins a change of its kind that it touches (one step, not transitively); it
  /// does not count towards a region's min_cells (ChangeCell::joined).
  bool few_frames_join = true;
  double added_min_ratio = 0.6;    ///< unexplained looks / observed looks
  double removed_min_ratio = 0.7;  ///< crossed looks / observed looks
  /// A cell the map's own evidence layer saw through in more than this share of its
  /// observations (misses / (hits + misses), from the logs merged before) is never "removed",
  /// and hid nothing from them (rays through it disocclude nothing): its Gaussian mixes
  /// surfaces that rays pass anyway, or holds traffic merged into the map.
  double removed_max_prior_miss_ratio = 0.3;
  /// Hysteresis for new surface: a cell unexplained in ≥ grow_ratio_factor × added_min_ratio of
  /// its observations, in ≥ grow_min_looks looks, that touches an added or changed cell
  /// (26-neighbourhood) becomes one too (one step, not transitively). A new object's edge and far
  /// side are seen by fewer points and more grazing rays. 0 disables (docs/change.md).
  double grow_ratio_factor = 0.5;
  double grow_min_looks = 2.0;
  double changed_normal_angle_deg = 25.0;
  uint32_t changed_min_points = 20;  ///< log points an NDT voxel needs for the normal test
  /// A cell of no change type whose points the map does not explain in at least this share of
  /// its looks (not new visibility) *disagrees* with the map (ChangeCell::disagrees), as added
  /// and changed cells do: too weak for a change, too strong to merge unreviewed (the worker
  /// holds or withholds its points). 0: only added and changed cells disagree.
  double disagree_min_ratio = 0.2;
  /// The log's cells next to a disagreeing cell (its 26 neighbours, and the cells up to this
  /// distance below it, m) go with it: the worker holds or withholds them too. They are the parts
  /// of the same object that a thick map Gaussian explains, such as the foot of an object
  /// standing on the ground.
  double disagree_margin_m = 1.0;

  int num_threads = 1;  ///< TBB threads (0 = all cores); results do not depend on it

  Status Validate() const;
};

/// What one AddFrame call did.
struct FrameChangeStats {
  FrameGate gate = FrameGate::kUsed;
  size_t points = 0;     ///< finite points within range and in added tiles
  size_t explained = 0;  ///< of the tested points (known, covered places)
  size_t unexplained = 0;
  double explained_ratio = 1.0;
  size_t rays = 0;
  size_t crossed_cells = 0;      ///< map-surface cells this frame saw through
  size_t disoccluded_cells = 0;  ///< unexplained cells seen only through map surface (not counted)
  size_t dynamic_points = 0;     ///< dynamic-labelled points used as occupancy (in range, in added tiles)
};

/// One observed cell of a change mask.
struct ChangeCell {
  VoxelKey key = VoxelKey::Zero();  ///< at the evidence resolution
  ChangeType type = ChangeType::kNone;
  bool map_surface = false;
  uint32_t hit_frames = 0;
  uint32_t unexplained_frames = 0;
  uint32_t crossed_frames = 0;   ///< map-surface cells: crossed; others: passed through
  uint32_t observed_frames = 0;  ///< hit_frames + crossed_frames
  uint32_t support = 0;          ///< frames supporting `type`
  double unexplained_looks = 0.0, crossed_looks = 0.0;
  double observed_looks = 0.0;  ///< the looks of the observed frames (see the file comment)
  /// Looks whose unexplained hits were new visibility (seen through map surface): not counted
  /// as unexplained.
  double disoccluded_looks = 0.0;
  /// Frames of the logs that built the map that hit this cell (the map's evidence layer; 0 when
  /// it has none here).
  uint32_t map_hits = 0;
  /// A change only because it touches one, with support from fewer than min_support_frames
  /// frames (ChangeConfig::few_frames_join).
  bool joined = false;
  double support_looks = 0.0;  ///< looks supporting `type`
  /// Added or changed, or no change but unexplained in ≥ disagree_min_ratio of its looks.
  bool disagrees = false;
  double confidence = 0.0;  ///< [0, 1]; 0 for kNone
  int64_t first_support_ns = 0, last_support_ns = 0, last_observed_ns = 0;
};

struct ChangeMaskStats {
  size_t frames = 0;  ///< AddFrame calls
  size_t frames_by_gate[kNumFrameGates] = {};
  size_t observed_cells = 0;
  size_t added = 0, removed = 0, changed = 0;  ///< cells
};

/// A log's change mask: every observed cell, sorted by key. Immutable, cheap to copy.
class ChangeMask {
 public:
  ChangeMask() = default;
  ChangeMask(double resolution, double tile_size, std::vector<ChangeCell> cells, ChangeMaskStats stats);
  double resolution() const { return resolution_; }
  double tile_size() const { return tile_size_; }
  const std::vector<ChangeCell>& cells() const { return *cells_; }
  /// Cells with a change, sorted by key.
  std::vector<ChangeCell> Changes() const;
  /// The cell (nullptr if this log did not observe it).
  const ChangeCell* Find(const VoxelKey& key) const;
  /// The log's evidence for the tiles' evidence layer: hits = hit_frames, misses =
  /// crossed_frames, last_observed. Sorted by key. (Route cells of candidate regions aside.)
  std::vector<KeyedEvidence> EvidenceDelta() const;
  const ChangeMaskStats& stats() const { return stats_; }

 private:
  double resolution_ = 0.5, tile_size_ = 64.0;
  std::shared_ptr<const std::vector<ChangeCell>> cells_ = std::make_shared<std::vector<ChangeCell>>();
  ChangeMaskStats stats_;
};

/// The looks of a log's frames, from their sensor positions in log order (map frame): frame i
/// stands for the travel from halfway to frame i−1 to halfway to frame i+1 (the whole way to its
/// one neighbour at either end; 1 look for a single frame), divided by look_spacing_m and
/// clamped to [min_looks_per_frame, max_looks_per_frame]. A spinning LiDAR that turns in place
/// casts the same rays, so only positions count. The sum over a stretch of road is its length
/// in looks, whatever the frame rate.
std::vector<double> FrameLooks(const std::vector<Vec3>& sensor_positions, const ChangeConfig& config);

/// Accumulates one log's change evidence against the map.
class ChangeAccumulator {
 public:
  struct Impl;
  /// Errors: INVALID_ARGUMENT for a bad config.
  static Result<ChangeAccumulator> Create(const ChangeConfig& config);
  ~ChangeAccumulator();
  ChangeAccumulator(ChangeAccumulator&&) noexcept;
  ChangeAccumulator& operator=(ChangeAccumulator&&) noexcept;

  /// Adds a map tile (its finest NDT layer and evidence layer). Errors: INVALID_ARGUMENT when the
  /// tile's evidence resolution differs from config.resolution_m, the NDT layer is missing, its
  /// resolution is not a multiple of the evidence resolution, or tiles disagree on tile size or
  /// layers; ALREADY_EXISTS when the tile was added before.
  Status AddMapTile(const Tile& tile);
  bool HasTile(TileKey key) const;
  /// Declares the cells this log will hit (the cells holding `centres`, map frame, in added
  /// tiles) before its frames arrive, so that rays passing through them count from the first
  /// frame on (without it, passes before a cell's first hit are not seen). The worker passes
  /// DynamicMap::StaticVoxelCentres() (same resolution). Errors: FAILED_PRECONDITION before any
  /// tile was added.
  Status SeedCells(const Points& centres);
  /// Adds one registered frame (see the file comment). `dynamic_points` (optional, map frame:
  /// the points dynamic removal took out of this frame, DynamicMap::RemoveDynamic's `removed`)
  /// are no evidence, but their cells count as occupied in this frame and the map Gaussians
  /// they lie on as seen, so rays through them cross nothing: dynamic removal also takes some
  /// points of static thin structures (tree crowns, car roofs, edges), and without them the map
  /// surface there looks seen through. `looks`: the frame's weight (FrameLooks; 1 for frames
  /// look_spacing_m apart). Errors: INVALID_ARGUMENT for a non-finite origin or negative looks;
  /// FAILED_PRECONDITION before any tile was added.
  Result<FrameChangeStats> AddFrame(const Points& static_points, const Vec3& sensor_origin, int64_t stamp_ns,
                                    const FrameQuality& quality, const Points* dynamic_points = nullptr,
                                    double looks = 1.0);
  /// The change mask of the evidence so far.
  ChangeMask Finish() const;

  const ChangeConfig& config() const;
  size_t MemoryBytes() const;

 private:
  explicit ChangeAccumulator(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hdmap::core
