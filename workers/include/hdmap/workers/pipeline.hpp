/// @file pipeline.hpp
/// @brief The jobs a worker runs against a map: a drive log (RunPipeline), a change region an
/// engineer accepted (ApplyReviewedRegion), and the undo of an applied job (RevertJob). Each
/// commits its tiles and report atomically (storage::TileStore::CommitJob) or nothing.
///
/// A drive-log job streams the log from the log store, one frame in memory at a time, through
/// four stages (docs/workers.md):
///  1. *register*: each frame against the map around its predicted pose (core::FrameRegistrar:
///     prediction, NDT, gates, bootstrap search), through a bounded tile cache. Rejected frames
///     are listed with their reason and excluded from what follows; a log whose accepted share
///     is below RegistrationConfig::min_accepted_ratio fails and commits nothing.
///  2. *dynamic*: the accepted frames ray cast and classified (core::DynamicAccumulator).
///  3. *change*: the accepted frames' static points against the map (core::ChangeAccumulator)
///     and into the log's delta tiles.
///  4. *publish*: the change mask clustered into regions and matched with the map's tracked
///     regions (core::ChangeLedger); static points inside regions not applied yet are held
///     aside with the region; confirmed regions are applied under the auto-merge policy (or once
///     accepted under review); the new tile versions and the report commit atomically, rebuilt
///     on newer tiles when another job committed first (the deltas are sums).
/// A job already committed commits nothing (`already_applied`).
///
/// Memory: the tile cache bound (tile_cache_bytes) + the dynamic and change accumulators (one
/// record per surface voxel of the log) + the log's delta tiles. Units: metres, radians, ns.
/// Thread-safety: each call is independent; concurrent jobs on one map are safe (optimistic
/// tile versions).
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "hdmap/core/change/change_accumulator.hpp"
#include "hdmap/core/change/change_regions.hpp"
#include "hdmap/core/dynamic/dynamic_accumulator.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/core/registration/frame_registrar.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::workers {

using RegistrationConfig = core::RegistrationConfig;

/// Every setting of the drive-log pipeline (hdmapd's and hdmap-worker's `pipeline:` section,
/// server/src/config.cpp, lists them with their ranges).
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

/// One accepted frame of the change stage, as a FrameObserver sees it.
struct ObservedFrame {
  const hdmap::v1::DriveLogFrame& frame;  ///< as read from the log (validated)
  const core::Pose& pose;                 ///< registered T_map_vehicle
  const core::Points& points;             ///< full resolution, vehicle frame, range-gated
  const std::vector<uint8_t>& labels;     ///< per point of `points`; empty when the frame has none
  const core::DynamicMap& dynamic;        ///< the log's classification
};

/// Evaluation hook on the change stage: sees every accepted frame with the log's dynamic
/// classification (truth-label scoring in the benchmark and the demo). Production jobs attach
/// none, and a job without an observer never decodes labels. Called only when dynamic removal
/// is on. OnFrame is called concurrently from the stage's threads, frames in any order:
/// implementations must be thread-safe and order-independent.
class FrameObserver {
 public:
  virtual ~FrameObserver() = default;
  virtual Status OnFrame(const ObservedFrame& f) = 0;
  /// Figures for the job's summary_json: members of a JSON object, without braces ("" for none).
  virtual std::string SummaryJson() const { return ""; }
};

struct PipelineInput {
  storage::Stores stores;
  storage::MapInfo map;
  core::MapProjector projector;  ///< the map's geo-referencing (from map.projector_yaml)
  std::string job_id;
  std::string log_id;
  FrameObserver* observer = nullptr;  ///< optional, not owned
};

/// One frame's registration outcome.
struct FrameOutcome {
  uint64_t index = 0;  ///< DriveLogFrame.index
  int64_t timestamp_ns = 0;
  bool accepted = false;
  std::string reject_reason;  ///< empty when accepted (core::FrameRegistrar's reasons)
  /// Set once NDT ran on the frame (accepted frames, and frames a gate rejected after it).
  std::optional<core::Alignment> alignment;
};

/// Stage timings and counts of a run (also the report's and the job's summary_json).
struct PipelineStats {
  uint64_t frames_total = 0, frames_accepted = 0, frames_rejected = 0;
  uint64_t bootstrap_frames = 0;  ///< frames aligned from a grid of starts (RegistrationConfig::bootstrap_*)
  uint64_t points_read = 0, points_dynamic = 0, points_merged = 0, points_held = 0;
  /// Points (and evidence cells) that disagree with the map near no region: neither merged nor held.
  uint64_t points_withheld = 0, cells_withheld = 0;
  uint64_t tiles_updated = 0;
  uint64_t regions_created = 0, regions_updated = 0, regions_confirmed = 0, regions_applied = 0;
  uint64_t tile_cache_loads = 0, tile_cache_evictions = 0, tile_cache_peak_bytes = 0;
  double ms_register = 0, ms_dynamic = 0, ms_change = 0, ms_update = 0;
  bool already_applied = false;  ///< the job had been committed before: nothing was done
  uint64_t map_version = 0;      ///< of the commit (0: nothing committed)
  std::string report_id;
  std::string observer_json;  ///< FrameObserver::SummaryJson, when one was attached
  std::string ToJson() const;
};

/// What a job did: the domain form of hdmap.v1.JobResult (ToProto in job_result_proto.hpp).
struct JobResult {
  std::vector<FrameOutcome> frames;  ///< drive-log jobs: every frame, in log order
  PipelineStats stats;
};

struct PipelineOutput {
  JobResult result;
  std::vector<storage::ChangeRegion> regions;  ///< as committed in the report
  /// The evidence cells (keys at the evidence resolution, sorted, unique) of the reported regions
  /// this log supported: its change mask as reported, for cell-level scoring.
  std::vector<core::VoxelKey> changed_cells;
  /// The log's whole change mask (every observed evidence cell with its counts), for scoring.
  core::ChangeMask mask;
};

/// Runs a drive-log job. Errors: the log or map cannot be read (NOT_FOUND, DATA_LOSS), the log
/// is unusable (FAILED_PRECONDITION with the reason: too few frames registered, no overlap with
/// the map, no GNSS), the progress callback's status, the store's commit errors. On error
/// nothing is committed.
Result<PipelineOutput> RunPipeline(const PipelineInput& input, const PipelineConfig& config,
                                   const ProgressFn& progress = {});

/// Applies an accepted, confirmed region: its held evidence is merged into the tiles and, for
/// removed and changed regions, the old surface in its cells is removed; the tiles and a report
/// holding the region (now applied) commit atomically. A region already applied, or a job already
/// committed, commits nothing (`already_applied`). `input.log_id` is ignored. Errors: NOT_FOUND
/// (region), FAILED_PRECONDITION (not accepted, or not confirmed yet: it is applied by the job
/// that confirms it), DATA_LOSS (its payload), the progress callback's, the store's.
Result<PipelineOutput> ApplyReviewedRegion(const PipelineInput& input, const std::string& region_id,
                                           const PipelineConfig& config, const ProgressFn& progress = {});

/// Reverts the job `target_job_id` in a new map version: per tile it wrote, the new tile is the
/// latest one plus the version before the target's minus the target's version
/// (core::WithoutContribution), so the target's statistics, evidence counts and provenance are
/// subtracted exactly (counts bit for bit; moments to rounding) while every later job's
/// contribution stays. Surface the target removed (an applied change region) comes back. Tiles
/// left empty are deleted. Not undone: evidence last-observed times (a max, not a sum) and the
/// change regions the target supported (their report entries and held evidence stay; review
/// them). Reverting the revert job re-applies the target. A revert job already committed
/// commits nothing (`already_applied`). Errors: FAILED_PRECONDITION (the target was never
/// applied; a later job removed part of what the target contributed: revert that one first),
/// INVALID_ARGUMENT, DATA_LOSS, the progress callback's, the store's.
Result<PipelineOutput> RevertJob(const PipelineInput& input, const std::string& target_job_id,
                                 const PipelineConfig& config, const ProgressFn& progress = {});

}  // namespace hdmap::workers
