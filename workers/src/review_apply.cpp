// Review-apply jobs: a region an engineer accepted under the review policy, applied in a commit
// of its own (its held evidence merged, the old surface in its cells removed).
#include "hdmap/workers/pipeline.hpp"
#include "stages/stages.hpp"

namespace hdmap::workers {

namespace {

// One attempt: ABORTED when another job wrote the region or one of the tiles since it was read.
Result<PipelineOutput> ApplyOnce(const PipelineInput& input, const std::string& region_id, const PipelineConfig& config,
                                 const stages::ProgressReporter& progress) {
  PipelineOutput out;
  PipelineStats& st = out.result.stats;
  HDMAP_ASSIGN_OR_RETURN(bool done, input.stores.tiles->IsJobApplied(input.map.map_id, input.job_id));
  HDMAP_ASSIGN_OR_RETURN(storage::MapInfo now, input.stores.tiles->GetMap(input.map.map_id));
  HDMAP_ASSIGN_OR_RETURN(storage::ChangeRegion region, input.stores.reports->GetRegion(input.map.map_id, region_id));
  if (region.review != storage::ReviewState::kAccepted) {
    return Status::FailedPrecondition("region " + region_id + " is not accepted");
  }
  if (region.state != storage::RegionState::kConfirmed) {
    return Status::FailedPrecondition("region " + region_id +
                                      " is accepted but not confirmed yet: the drive that confirms it applies it");
  }
  HDMAP_ASSIGN_OR_RETURN(RegionPayload pl, DecodeRegionPayload(region.held_evidence));
  if (done || pl.applied) {
    st.already_applied = true;
    return out;
  }
  const auto t0 = std::chrono::steady_clock::now();
  HDMAP_ASSIGN_OR_RETURN(MapSnapshot cache, MapSnapshot::Open(input.stores.tiles, input.map, config.tile_cache_bytes));
  const core::TileConfig& tc = input.map.tile_config;
  HDMAP_ASSIGN_OR_RETURN(auto held, stages::DecodeHeld(pl));
  const core::TrackedRegion tracked = pl.region;
  std::map<core::TileKey, core::Tile> added;
  stages::RemovalMap removals;
  HDMAP_RETURN_IF_ERROR(stages::CollectApplication(tracked, std::move(held), tc.evidence_resolution,
                                                   core::TileGrid(tc.tile_size), &pl, &added, &removals));
  std::set<core::TileKey> keys;
  for (const auto& [k, t] : added) keys.insert(k);
  for (const auto& [k, r] : removals) keys.insert(k);
  HDMAP_RETURN_IF_ERROR(progress.Report("apply", 0, keys.size()));
  storage::JobCommit commit;
  commit.map_id = input.map.map_id;
  commit.job_id = input.job_id;
  commit.region_guard = storage::RegionGuard{now.map_version, region.bbox_min, region.bbox_max};
  HDMAP_ASSIGN_OR_RETURN(commit.tiles,
                         stages::BuildTileWrites(cache, tc, input.map.map_id, keys, {}, added, removals, {}, nullptr));
  region.held_evidence = EncodeRegionPayload(pl);
  storage::ChangeReport& report = commit.report.emplace();
  report.map_id = input.map.map_id;
  report.job_id = input.job_id;
  report.created_ns = stages::NowNs();
  report.regions.push_back(region);
  st.regions_applied = 1;
  st.tiles_updated = commit.tiles.size();
  st.ms_update = stages::MsSince(t0);
  report.summary_json = st.ToJson();
  HDMAP_RETURN_IF_ERROR(progress.Report("commit", keys.size(), keys.size()));
  HDMAP_ASSIGN_OR_RETURN(st.map_version, input.stores.tiles->CommitJob(commit));
  st.report_id = stages::ReportIdOf(input.map.map_id, input.job_id);
  out.regions.push_back(region);
  return out;
}

}  // namespace

Result<PipelineOutput> ApplyReviewedRegion(const PipelineInput& input, const std::string& region_id,
                                           const PipelineConfig& config, const ProgressFn& progress_fn) {
  const stages::ProgressReporter progress(progress_fn);
  HDMAP_RETURN_IF_ERROR(progress.Report("apply", 0, 0));
  // A drive that supported the region or touched its tiles since they were read: read both again.
  return stages::RetryConflicts<PipelineOutput>([&](int) { return ApplyOnce(input, region_id, config, progress); });
}

}  // namespace hdmap::workers
