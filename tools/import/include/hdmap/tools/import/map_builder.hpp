/// @file map_builder.hpp
/// @brief Building a base map (a map directory, map_dir.hpp) from a drive log with known poses:
/// `hdmapctl map build`.
///
/// Per frame, in log order (the log is streamed: one frame in memory at a time):
///  1. **Pose** T_map_vehicle at the frame timestamp, from
///     - the frame's T_local_vehicle (the map frame is then the log's local frame,
///       header.local_frame), or, failing that,
///     - GNSS + INS through a map projector: p_antenna = projector.Forward(lat, lon, h);
///       R_map_vehicle = R_map_enu(lat, lon) · R_enu_vehicle (INS quaternion);
///       p_vehicle = p_antenna − R_map_vehicle · t_vehicle_gnss (the header's lever arm).
///       The projector is the given one, or LocalCartesian at the first fix. Frames without a
///       fix (or with fix type NONE) are skipped and counted.
///  2. **Points** sensor → vehicle (T_vehicle_sensor of the frame's sensor) → map, optionally
///     gated by range and voxel-downsampled, and **deskewed** when the frame has per-point time
///     offsets: each point moves with the vehicle's motion between this frame and the next
///     (interpolated on SE(3)); for the last frame the previous motion is extrapolated.
///  3. **Refinement** (optional): scan-to-map NDT (multi-resolution, one level per tile layer,
///     coarse to fine) of the downsampled scan against the map built so far (the tiles around
///     the predicted pose). Prediction: log poses → the prior corrected by the last accepted
///     correction (T_corr · T_prior); GNSS poses → the previous pose moved by the frame's wheel
///     odometry (or the last motion), because GNSS noise (metres, white) is larger than the NDT
///     basin while odometry over 0.1 s is not; the prediction is shifted back towards the fixes when
///     it drifts too far from their recent mean. The result is accepted when the alignment converged and the correction
///     stays within the gate; otherwise the predicted pose is used (counted). There is no global
///     optimization: a GNSS-posed refined map is anchored by the first fix and by the re-anchoring
///     bound, not by all fixes.
///  4. **Insert** into the tiles (InsertIntoTiles semantics; provenance = job id, by default the
///     log id) through a TileAccumulator, so at most `max_resident_tiles` tiles are in memory.
///  5. **Evidence** (`evidence`, on by default): a second pass over the log fills each tile's
///     evidence layer (TileConfig::evidence_resolution, 0.5 m) by the rule of core::FrameEvidence
///     (core/tile/frame_evidence.hpp): per frame and evidence cell at most one *hit* and at most
///     one *miss*, with rays truncated at `evidence_max_range_m`, `evidence_skip_cells` cells
///     before a ray's end and `evidence_hit_clearance_cells` around a hit without a miss;
///     last_observed_ns = the latest such frame's time. With `evidence_misses_near_points`
///     (default) misses are recorded only in cells whose finest-layer NDT voxel holds map points:
///     those are the only cells where the change detector can find map surface (a Gaussian or
///     evidence hits), and free space would otherwise multiply the size of the layer. The second
///     pass runs after the NDT layers are complete, so a cell collects the misses of every frame,
///     also those before its first hit. It uses the poses of the first pass and the same points,
///     through the same TileAccumulator (same memory bound).
///
/// Units: metres, radians (degrees only where the name says so). The result is deterministic for
/// a given log and config (NDT is deterministic across thread counts).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/tools/import/pose_file.hpp"

namespace hdmap::tools {

enum class PoseSource {
  kAuto,  ///< T_local_vehicle if the first frame has one, else GNSS + INS
  kLog,   ///< T_local_vehicle (frames without one: INVALID_ARGUMENT)
  kGnss,  ///< GNSS + INS through the projector
};
Result<PoseSource> ParsePoseSource(const std::string& name);  ///< "auto", "log", "gnss"
const char* PoseSourceName(PoseSource s);

struct RefineConfig {
  double source_voxel = 0.5;         ///< scan downsampling for the alignment (m)
  core::NdtConfig ndt;               ///< DIRECT7, the NDT engine's defaults
  double max_correction_m = 2.0;     ///< gate: |translation| of T_refined · T_predicted⁻¹ ...
  double max_correction_deg = 10.0;  ///< ... and its rotation angle
  double map_margin_m = 10.0;        ///< tiles within the scan's x/y extent plus this margin ...
  double map_radius_m = 80.0;        ///< ... and within this x/y distance of the predicted position
  size_t min_map_cells = 50;         ///< fewer finest-layer cells around the scan: not refined
  /// The NDT target is rebuilt from the tiles when the vehicle moved this far since the last
  /// build, or after rebuild_frames frames, or when the set of tiles changed; in between the
  /// previous target is reused (it lacks only the last few frames).
  double rebuild_distance_m = 2.0;
  int rebuild_frames = 10;
  /// GNSS poses: the prediction is the previous pose moved by the wheel odometry (or the last
  /// motion), not the noisy fix; when the mean offset between the fixes and the predictions over
  /// the last 20 frames exceeds this, the prediction is shifted by that mean (counted in
  /// refine_reanchored; it leaves a seam in the map).
  double max_gnss_deviation_m = 10.0;
};

struct MapBuildConfig {
  std::string map_id;      ///< "" = the log's map_id, or its log_id if that is empty
  std::string job_id;      ///< provenance of every point; "" = the log id
  core::TileConfig tiles;  ///< 64 m tiles, NDT layers 2 m and 1 m, evidence 0.5 m
  PoseSource pose_source = PoseSource::kAuto;
  /// GNSS poses: the map frame (default LocalCartesian at the first fix, WGS84 heights).
  /// Log poses: recorded in the map directory as the local frame's geo-reference (default Local).
  std::optional<core::ProjectorInfo> projector;
  std::string geoid_pgm;     ///< EGM2008 geoid grid for a projector with that vertical datum
  double min_range_m = 0.0;  ///< drop points closer to the sensor (0 = keep all)
  double max_range_m = 0.0;  ///< drop points farther from the sensor (0 = keep all)
  double voxel_m = 0.0;      ///< per-frame voxel downsampling before insertion (0 = none)
  bool deskew = true;        ///< use per-point time offsets when present
  bool refine = false;
  RefineConfig refine_config;
  size_t max_resident_tiles = 64;  ///< tiles in memory (the rest is spilled to the map directory)
  /// Evidence layer (step 5 above): hits and misses per evidence cell and frame.
  bool evidence = true;
  /// Rays are truncated here (m from the sensor): misses up to this range, no hit at its end.
  /// At most 150 m per 0.5 m of evidence resolution (the per-frame cell sets are bitmaps of
  /// (2·range / resolution)³ bits: 1.8 MB at 60 m and 0.5 m).
  double evidence_max_range_m = 60.0;
  /// Cells before a ray's end cell that get no miss (grazing rays run through their surface's cells).
  int evidence_skip_cells = 1;
  /// No miss in cells within this many cells (Chebyshev, 0-3) of a cell the same frame hit: rays
  /// skimming the frame's own surfaces (silhouette edges, grazing ground) prove nothing.
  int evidence_hit_clearance_cells = 1;
  /// Misses only in cells whose finest NDT voxel holds map points (false: in every crossed cell).
  bool evidence_misses_near_points = true;
  int64_t max_frames = -1;  ///< stop after this many frames (-1 = all)
  bool overwrite = false;   ///< replace an existing map directory
  bool sync = true;         ///< fsync the map directory's files
  bool keep_poses = true;   ///< fill MapBuildSummary::poses
  std::string source_text;  ///< map.yaml `source` ("" = a description of the build)
};

/// The pose used for one frame.
struct FramePose {
  uint64_t index = 0;
  int64_t timestamp_ns = 0;
  core::Pose prior = core::Pose::Identity();  ///< T_map_vehicle from the log or GNSS/INS
  core::Pose pose = core::Pose::Identity();   ///< the pose used for insertion
  bool refined = false;                       ///< an alignment ran
  bool accepted = false;                      ///< and its result was used
  int iterations = 0;
  double nvtl = 0.0;
};

struct MapBuildSummary {
  std::string map_dir, map_id, job_id, frame;
  PoseSource pose_source = PoseSource::kAuto;  ///< what was used (kLog or kGnss)
  core::ProjectorInfo projector;
  uint64_t frames_read = 0;
  uint64_t frames_used = 0;
  uint64_t frames_skipped = 0;  ///< no GNSS fix (GNSS poses)
  uint64_t frames_deskewed = 0;
  uint64_t points_read = 0;
  uint64_t points_inserted = 0;
  uint64_t refine_attempted = 0, refine_accepted = 0, refine_rejected = 0;
  uint64_t refine_reanchored = 0;      ///< GNSS predictions shifted back to the fixes' mean
  uint64_t refine_target_builds = 0;   ///< NDT targets built from tiles
  double max_prior_deviation_m = 0.0;  ///< largest |translation| between a used pose and its prior
  size_t tiles = 0;
  std::vector<uint64_t> cells_per_layer;  ///< NDT cells (count ≥ 1) per layer, summed over tiles
  uint64_t tile_bytes = 0;
  size_t peak_resident_tiles = 0;
  uint64_t tile_spills = 0, tile_reloads = 0;
  /// Evidence (when config.evidence): hit and miss counts added (cell-frames), evidence cells of
  /// the finished map, rays cast, and the time of the evidence pass (part of `seconds`).
  uint64_t evidence_hits = 0, evidence_misses = 0, evidence_cells = 0, evidence_rays = 0;
  double evidence_seconds = 0.0;
  double seconds = 0.0;
  std::vector<FramePose> poses;  ///< one per used frame (when keep_poses)
};

/// Builds the map directory `out_dir` from the drive log at `log_path`. Errors: the log reader's
/// (NOT_FOUND, DATA_LOSS with chunk and offset), INVALID_ARGUMENT (bad config; a frame without
/// the pose source's data; an unknown sensor id), ALREADY_EXISTS (out_dir holds a map and
/// !overwrite), FAILED_PRECONDITION (a projector that cannot be built, e.g. EGM2008 without a
/// geoid), and file-system errors. On error no map.yaml is written.
Result<MapBuildSummary> BuildMapFromLog(const std::string& log_path, const std::string& out_dir,
                                        const MapBuildConfig& config);

/// The used poses of a build as a TUM trajectory (t x y z qx qy qz qw, map frame).
std::vector<StampedPose> UsedPoses(const MapBuildSummary& summary);

}  // namespace hdmap::tools
