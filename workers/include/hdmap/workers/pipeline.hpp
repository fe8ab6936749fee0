/// @file pipeline.hpp
/// @brief One job = one drive log: register it against the tiled map, remove dynamic voxels,
/// compute the change mask and regions, and publish new tile versions and a change report in one
/// atomic commit (storage::TileStore::CommitJob).
///
/// **Passes over the log** (streamed from the log store, one frame in memory at a time):
///  1. *register*: per frame, the GNSS/INS prior (storage/log frame_geometry) → a prediction
///     (the previous registered pose moved by wheel odometry or constant velocity; the GNSS prior
///     when there is no previous pose or the prediction drifted more than max_gnss_deviation_m
///     from it) → multi-resolution scan-to-map NDT against the tiles around the prediction,
///     loaded through a bounded LRU tile cache (TileCache). A frame is accepted when the
///     alignment converged, its correction is within the gate, and its NVTL is at least
///     min_nvtl; otherwise it is listed with its reason and excluded from everything after.
///     Accepted frames feed the dynamic filter's surfaces (DynamicAccumulator phase 1).
///     A log whose accepted share is below min_accepted_ratio fails with that reason and commits
///     nothing.
///  2. *dynamic*: the accepted frames again, ray cast (phase 2), then classified.
///  3. *change + merge*: the accepted frames a third time: dynamic points removed; the static
///     points feed the change detector (gated per frame by its registration covariance) and the
///     log's delta tiles.
///  4. *update*: the change mask is clustered into regions and matched with the regions already
///     tracked for the map (ChangeLedger, rebuilt from the report store: `held_evidence` keeps
///     each region's cells and status). Static points inside an unconfirmed region are held aside
///     (in the region's held_evidence), so later drives keep comparing against the old map;
///     everything else is merged into the tiles, with the log's evidence counts. A region that is
///     confirmed (K logs) under the auto-merge policy is applied: its held points are merged and
///     the old map surface in its cells is removed (removed/changed regions). Under the review
///     policy confirmed regions wait for ReviewChange (ApplyReviewedRegion below). Tiles and the
///     report commit atomically; a job already applied commits nothing (idempotent). Tile writes
///     carry the snapshot's versions: when another job committed one of them first, the writes
///     are rebuilt on the newer tiles and committed again (the deltas are sums).
///
/// Memory: the tile cache bound (tile_cache_bytes) + the dynamic and change accumulators (one
/// record per surface voxel of the log) + the log's delta tiles. Units: metres, radians, ns.
#pragma once

#include <atomic>
#include <functional>
#include <string>
#include <vector>

#include "hdmap/core/change/change_detector.hpp"
#include "hdmap/core/change/change_regions.hpp"
#include "hdmap/core/dynamic/dynamic_filter.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/v1/jobs.pb.h"

namespace hdmap::workers {

struct RegistrationConfig {
  core::NdtConfig ndt;                ///< the engine's defaults (DIRECT7), multi-resolution over the tile layers
  double source_voxel_m = 0.5;        ///< scan downsampling for the alignment
  double min_range_m = 2.0;           ///< points closer to the sensor are dropped (the ego vehicle)
  double max_range_m = 80.0;          ///< and farther ones
  double map_radius_m = 60.0;         ///< tiles within this x/y distance of the prediction form the target
  size_t min_map_cells = 50;          ///< fewer finest-layer cells there: the frame is rejected ("no_map")
  double max_correction_m = 3.0;      ///< |registered − predicted| gate (GNSS noise 1–2 m plus bias)
  double max_correction_deg = 5.0;    ///< rotation gate
  double max_gnss_deviation_m = 8.0;  ///< a prediction farther than this from the GNSS prior is replaced by it
  double min_nvtl = 0.5;              ///< accepted frames need at least this NVTL
  /// Bootstrap: a frame with no trusted previous pose (the first one, or after
  /// reset_after_rejections rejections in a row) starts from the GNSS/INS prior alone, whose
  /// error can exceed the NDT basin; a wrong minimum found there then seeds every prediction
  /// after it (measured: a 3.9 m prior error gave 40 frames registered 4 m off along the road,
  /// NVTL ≈ 0.65 against ≈ 1.4 for the right pose). So a bootstrap frame is aligned from the
  /// prior and from a grid of starts around it (offsets of ±k·bootstrap_step_m, k ≤
  /// bootstrap_steps, along and across the vehicle's heading) and keeps the converged result
  /// with the highest NVTL; its correction gate is max_bootstrap_correction_m. 0 steps: the
  /// prior only.
  double bootstrap_step_m = 2.0;
  int bootstrap_steps = 2;
  double max_bootstrap_correction_m = 6.0;
  /// This many rejected frames in a row end the motion chain: the next frame bootstraps (a
  /// chain anchored wrong predicts wrong, and its correction gate then rejects the right pose).
  int reset_after_rejections = 2;
  double min_accepted_ratio = 0.5;  ///< a log with fewer accepted frames fails
  Status Validate() const;
};

struct PipelineConfig {
  RegistrationConfig registration;
  /// Accepted frames' points are voxel-downsampled at this size (m) before dynamic removal,
  /// change detection and merging (0 = all points): a 64-beam scan holds ~100k points, most of
  /// them on the road near the vehicle.
  double work_voxel_m = 0.1;
  core::DynamicConfig dynamic;
  bool remove_dynamic = true;  ///< false: skip dynamic removal (ablation in hdmap-bench pipeline)
  core::ChangeConfig change;
  core::ClusterConfig cluster;
  core::LedgerConfig ledger;             ///< confirm_logs is taken from the map's confirmations_k
  size_t tile_cache_bytes = 512u << 20;  ///< decoded map tiles held in memory
  int num_threads = 0;                   ///< TBB threads for NDT, rays, change (0 = all cores)
  Status Validate() const;
};

/// Progress callback: called at stage changes and every few frames. A non-OK return stops the
/// job with that status (CANCELLED for a cancel request, ABORTED for a lost lease).
using ProgressFn = std::function<Status(const storage::JobProgress&)>;

struct PipelineInput {
  storage::Stores stores;
  storage::MapInfo map;
  core::MapProjector projector;  ///< the map's geo-referencing (from map.projector_yaml)
  std::string job_id;
  std::string log_id;
};

/// Stage timings and counts of a run (also in JobResult.summary_json).
struct PipelineStats {
  uint64_t frames_total = 0, frames_accepted = 0, frames_rejected = 0;
  uint64_t bootstrap_frames = 0;  ///< frames aligned from a grid of starts (RegistrationConfig::bootstrap_*)
  uint64_t points_read = 0, points_dynamic = 0, points_merged = 0, points_held = 0;
  uint64_t tiles_updated = 0;
  uint64_t regions_created = 0, regions_updated = 0, regions_confirmed = 0, regions_applied = 0;
  uint64_t tile_cache_loads = 0, tile_cache_evictions = 0, tile_cache_peak_bytes = 0;
  /// When the log carries per-point truth labels (simulator logs: 1 static, 2 dynamic), the
  /// dynamic filter is scored against them at full resolution (the labels never influence it):
  /// SA = static points kept / static, DA = dynamic points removed / dynamic. -1: no labels.
  uint64_t labelled_static = 0, labelled_dynamic = 0, static_kept = 0, dynamic_removed = 0;
  double dynamic_sa = -1, dynamic_da = -1;
  double ms_register = 0, ms_dynamic = 0, ms_change = 0, ms_update = 0;
  bool already_applied = false;  ///< the job had been committed before: nothing was done
  uint64_t map_version = 0;      ///< of the commit (0: nothing committed)
  std::string report_id;
  std::string ToJson() const;
};

struct PipelineOutput {
  hdmap::v1::JobResult result;  ///< per-frame quality, counts, report id, map version
  PipelineStats stats;
  std::vector<storage::ChangeRegion> regions;  ///< as committed in the report
  /// The evidence cells (keys at the evidence resolution, sorted, unique) of the reported regions
  /// this log supported: its change mask as reported, for cell-level scoring.
  std::vector<core::VoxelKey> changed_cells;
  /// The log's whole change mask (every observed evidence cell with its counts), for scoring.
  core::ChangeMask mask;
};

/// Runs the whole job. Errors: the log or map cannot be read (NOT_FOUND, DATA_LOSS), the log is
/// unusable (FAILED_PRECONDITION with the reason: too few frames registered, no overlap with
/// the map, no GNSS), the progress callback's status, the store's commit errors. On error
/// nothing is committed.
Result<PipelineOutput> RunPipeline(const PipelineInput& input, const PipelineConfig& config,
                                   const ProgressFn& progress = {});

/// Jobs whose log id is "review:<region id>" apply a change region an engineer accepted under the
/// review policy (hdmapd's ReviewChange enqueues them; they carry no drive log).
inline constexpr char kReviewJobPrefix[] = "review:";

/// Applies an accepted, confirmed region: its held evidence is merged into the tiles and, for
/// removed and changed regions, the old surface in its cells is removed; the tiles and a report
/// holding the region (now applied) commit atomically. A region already applied, or a job already
/// committed, commits nothing (`already_applied`). `input.log_id` is ignored. Errors: NOT_FOUND
/// (region), FAILED_PRECONDITION (not accepted, or not confirmed yet: it is applied by the job
/// that confirms it), DATA_LOSS (its payload), the store's.
Result<PipelineOutput> ApplyReviewedRegion(const PipelineInput& input, const std::string& region_id,
                                           const PipelineConfig& config);

/// Jobs whose log id is "revert:<job id>" undo an applied job (hdmapd's RevertJob enqueues them).
inline constexpr char kRevertJobPrefix[] = "revert:";

/// Reverts the job `target_job_id` in a new map version: per tile it wrote, the new tile is the
/// latest one plus the version before the target's minus the target's version, so the target's
/// statistics, evidence counts and provenance are subtracted exactly (counts bit for bit; moments
/// to rounding) while every later job's contribution stays. Surface the target removed (an
/// applied change region) comes back. Tiles left empty are deleted. Not undone: evidence
/// last-observed times (a max, not a sum) and the change regions the target supported (their
/// report entries and held evidence stay; review them). Reverting the revert job re-applies the
/// target. A revert job already committed commits nothing (`already_applied`). Errors:
/// FAILED_PRECONDITION (the target was never applied; a later job removed part of what the target
/// contributed: revert that one first), INVALID_ARGUMENT, DATA_LOSS, the store's.
Result<PipelineOutput> RevertJob(const PipelineInput& input, const std::string& target_job_id,
                                 const PipelineConfig& config);

}  // namespace hdmap::workers
