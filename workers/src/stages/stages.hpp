// The stages of a drive-log job (docs/workers.md), each a function from its inputs to a value
// the next stage takes:
//   Register        the log's frames → RegisteredLog (per-frame outcome, accepted poses, the
//                   dynamic filter's surfaces)
//   ClassifyDynamic the accepted frames ray cast → core::DynamicMap
//   DetectChanges   the accepted frames' static points against the map → ChangeEvidence (the
//                   change mask and the log's delta tiles)
//   Publish         regions tracked, evidence held or applied, tile writes and report → one
//                   atomic commit
// Review-apply and revert jobs (review_apply.cpp, revert.cpp) reuse the commit helpers below.
// Internal to hdmap_workers.
#pragma once

#include <chrono>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "hdmap/core/change/change_accumulator.hpp"
#include "hdmap/core/change/change_regions.hpp"
#include "hdmap/core/dynamic/dynamic_accumulator.hpp"
#include "hdmap/core/registration/frame_registrar.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/workers/map_snapshot.hpp"
#include "hdmap/workers/pipeline.hpp"
#include "hdmap/workers/region_payload.hpp"

namespace hdmap::workers::stages {

double MsSince(std::chrono::steady_clock::time_point t0);
int64_t NowNs();

/// Progress of a drive-log job: the stage, frames done of total, an ETA from the time so far.
class ProgressReporter {
 public:
  explicit ProgressReporter(const ProgressFn& fn) : fn_(fn) {}
  Status Report(const std::string& stage, uint64_t done, uint64_t total) const;

 private:
  const ProgressFn& fn_;
  std::chrono::steady_clock::time_point t_start_ = std::chrono::steady_clock::now();
};

/// What every stage of one job reads.
struct JobContext {
  const PipelineInput& in;
  const PipelineConfig& cfg;
  core::TileGrid grid;
  std::string log_path;
  const ProgressReporter& progress;
};

/// One frame that registration accepted: later stages recompute its points from the log with
/// this pose, so nothing but poses is kept between stages.
struct AcceptedFrame {
  uint64_t index = 0;
  int64_t stamp_ns = 0;
  core::Pose pose = core::Pose::Identity();
  core::FrameQuality quality;
};

struct RegisteredLog {
  std::vector<FrameOutcome> frames;     ///< every frame of the log, in log order
  std::vector<AcceptedFrame> accepted;  ///< in log order
  std::map<uint64_t, size_t> accepted_by_index;
  uint64_t bootstrap_frames = 0, points_read = 0;
  std::optional<core::DynamicAccumulator> surfaces;  ///< the dynamic filter after its surface phase
  double ms = 0;
  const AcceptedFrame* Find(uint64_t index) const {
    auto it = accepted_by_index.find(index);
    return it == accepted_by_index.end() ? nullptr : &accepted[it->second];
  }
};

/// Stage 1. Errors: reading the log, the store's, FAILED_PRECONDITION when the log has no frames
/// or too few registered (RegistrationConfig::min_accepted_ratio; the message counts the reasons).
Result<RegisteredLog> Register(const JobContext& ctx, MapSnapshot& cache);

/// Stage 2: consumes `log.surfaces`.
Result<core::DynamicMap> ClassifyDynamic(const JobContext& ctx, RegisteredLog& log, double* ms);

/// The regions tracked for the map (from the report store), with their stored rows and payloads,
/// and the map version they were read at (the commit's RegionGuard).
struct TrackedRegions {
  uint64_t read_at_map_version = 0;
  std::optional<core::ChangeLedger> ledger;
  std::map<uint64_t, storage::ChangeRegion> stored;  ///< by ledger id
  std::map<uint64_t, RegionPayload> payloads;
};
Result<TrackedRegions> LoadTrackedRegions(const JobContext& ctx);

struct ChangeEvidence {
  core::ChangeMask mask;
  std::map<core::TileKey, core::Tile> delta;  ///< the log's static points per tile
  uint64_t points_dynamic = 0;
  double ms = 0;
};
/// Stage 3. `observer` (optional) sees each accepted frame's dynamic split.
Result<ChangeEvidence> DetectChanges(const JobContext& ctx, const RegisteredLog& log, const core::DynamicMap& dynamic,
                                     const core::ChangeLedger& ledger, MapSnapshot& cache, FrameObserver* observer);

struct Publication {
  uint64_t map_version = 0;
  std::string report_id;
  uint64_t points_merged = 0, points_held = 0, tiles_updated = 0;
  uint64_t points_withheld = 0, cells_withheld = 0;  ///< disagreeing with the map, near no region: not merged
  uint64_t regions_created = 0, regions_updated = 0, regions_confirmed = 0, regions_applied = 0;
  std::vector<storage::ChangeRegion> regions;
  std::vector<core::VoxelKey> changed_cells;
};
/// Stage 4. `summary` makes the report's summary_json from the publication's counts (called
/// before each commit attempt). The commit carries the tiles' snapshot versions and a
/// RegionGuard over the log's observed extent at `tracked.read_at_map_version`; when another job
/// committed first (ABORTED), the regions are read again (`tracked` is replaced), the tiles
/// taken from a fresh snapshot, and the stage runs again from `evidence` (left unchanged), up
/// to kCommitAttempts times: two jobs on one map never lose each other's tiles or region support.
using SummaryFn = std::function<std::string(const Publication&)>;
Result<Publication> Publish(const JobContext& ctx, const ChangeEvidence& evidence, TrackedRegions& tracked,
                            MapSnapshot& cache, const SummaryFn& summary);

/// Runs `attempt(n)` for n = 0, 1, ... while it returns ABORTED (another job committed first:
/// the attempt re-reads what it depends on), at most kCommitAttempts times; still ABORTED then,
/// UNAVAILABLE naming the last conflict.
inline constexpr int kCommitAttempts = 8;
template <typename T, typename Fn>
Result<T> RetryConflicts(const Fn& attempt) {
  Result<T> r = attempt(0);
  for (int n = 1; n < kCommitAttempts && !r.ok() && r.status().code() == StatusCode::kAborted; ++n) r = attempt(n);
  if (!r.ok() && r.status().code() == StatusCode::kAborted) {
    return Status::Unavailable("commit kept conflicting with other jobs after " + std::to_string(kCommitAttempts) +
                               " attempts: " + r.status().message());
  }
  return r;
}

// ---- commit helpers (publish, review apply, revert) ----

using RemovalMap = std::map<core::TileKey, std::vector<const core::TrackedRegion*>>;

/// The tile writes of one commit: for each key, the map tile (from `cache`) minus the old
/// surface in `removals`' cells, plus `delta` and `added` and the `evidence` counts.
/// `points_merged` (optional) grows by the delta's points.
Result<std::vector<storage::TileWrite>> BuildTileWrites(
    MapSnapshot& cache, const core::TileConfig& tc, const std::string& map_id, const std::set<core::TileKey>& keys,
    const std::map<core::TileKey, core::Tile>& delta, const std::map<core::TileKey, core::Tile>& added,
    const RemovalMap& removals, const std::map<core::TileKey, std::vector<core::KeyedEvidence>>& evidence,
    uint64_t* points_merged);

/// Commits `commit`; when another job committed one of its tiles since the snapshot (ABORTED),
/// rebuilds the writes with `build` on a fresh snapshot and tries again (the deltas are sums).
using BuildWritesFn = std::function<Result<std::vector<storage::TileWrite>>(MapSnapshot&)>;
Result<uint64_t> CommitRebuilding(const PipelineInput& in, size_t cache_bytes, storage::JobCommit* commit,
                                  const BuildWritesFn& build);

/// Applying a region: its held evidence joins `added` and, unless it is an addition, its cells'
/// old surface is queued for removal. Marks the payload applied and empties its held evidence.
Status CollectApplication(const core::TrackedRegion& r, std::map<core::TileKey, core::Tile> held, double eres,
                          const core::TileGrid& grid, RegionPayload* pl, std::map<core::TileKey, core::Tile>* added,
                          RemovalMap* removals);

Result<std::map<core::TileKey, core::Tile>> DecodeHeld(const RegionPayload& pl);

/// The evidence-resolution keys of a tracked region's cells.
std::vector<core::VoxelKey> CellKeys(const core::TrackedRegion& r);

/// "rep:<map>:<job>", the id of the report a job's commit writes.
std::string ReportIdOf(const std::string& map_id, const std::string& job_id);

}  // namespace hdmap::workers::stages
