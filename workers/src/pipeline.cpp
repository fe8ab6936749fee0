// The drive-log job: the four stages strung together (stages/stages.hpp), and the settings'
// validation and the run's summary.
#include "hdmap/workers/pipeline.hpp"

#include <cmath>
#include <sstream>

#include "stages/stages.hpp"

namespace hdmap::workers {

Result<PipelineOutput> RunPipeline(const PipelineInput& in, const PipelineConfig& cfg, const ProgressFn& progress_fn) {
  if (in.map.map_id.empty()) return Status::InvalidArgument("pipeline: no map");
  HDMAP_RETURN_IF_ERROR(cfg.Validate());
  PipelineOutput out;
  PipelineStats& st = out.result.stats;
  HDMAP_ASSIGN_OR_RETURN(st.already_applied, in.stores.tiles->IsJobApplied(in.map.map_id, in.job_id));
  if (st.already_applied) return out;
  const stages::ProgressReporter progress(progress_fn);
  HDMAP_ASSIGN_OR_RETURN(std::string log_path, in.stores.logs->LogPath(in.log_id));
  const stages::JobContext ctx{in, cfg, core::TileGrid(in.map.tile_config.tile_size), log_path, progress};
  HDMAP_ASSIGN_OR_RETURN(MapSnapshot cache, MapSnapshot::Open(in.stores.tiles, in.map, cfg.tile_cache_bytes));
  if (cache.versions().empty()) {
    return Status::FailedPrecondition("map " + in.map.map_id + " has no tiles yet: import a base map first");
  }

  HDMAP_RETURN_IF_ERROR(progress.Report("register", 0, 0));
  HDMAP_ASSIGN_OR_RETURN(stages::RegisteredLog log, stages::Register(ctx, cache));
  const uint64_t frames = log.frames.size();
  st.frames_total = frames;
  st.frames_accepted = log.accepted.size();
  st.frames_rejected = frames - log.accepted.size();
  st.bootstrap_frames = log.bootstrap_frames;
  st.points_read = log.points_read;
  st.ms_register = log.ms;

  HDMAP_RETURN_IF_ERROR(progress.Report("dynamic", 0, frames));
  HDMAP_ASSIGN_OR_RETURN(core::DynamicMap dynamic, stages::ClassifyDynamic(ctx, log, &st.ms_dynamic));

  HDMAP_RETURN_IF_ERROR(progress.Report("change", 0, frames));
  HDMAP_ASSIGN_OR_RETURN(stages::TrackedRegions tracked, stages::LoadTrackedRegions(ctx));
  HDMAP_ASSIGN_OR_RETURN(stages::ChangeEvidence evidence,
                         stages::DetectChanges(ctx, log, dynamic, *tracked.ledger, cache, in.observer));
  st.points_dynamic = evidence.points_dynamic;
  st.ms_change = evidence.ms;
  if (in.observer) st.observer_json = in.observer->SummaryJson();

  HDMAP_RETURN_IF_ERROR(progress.Report("update", frames, frames));
  const auto t_publish = std::chrono::steady_clock::now();
  auto summary = [&](const stages::Publication& p) {
    st.points_merged = p.points_merged, st.points_held = p.points_held, st.tiles_updated = p.tiles_updated;
    st.points_withheld = p.points_withheld, st.cells_withheld = p.cells_withheld;
    st.regions_created = p.regions_created, st.regions_updated = p.regions_updated;
    st.regions_confirmed = p.regions_confirmed, st.regions_applied = p.regions_applied;
    st.tile_cache_loads = cache.loads(), st.tile_cache_evictions = cache.evictions();
    st.tile_cache_peak_bytes = cache.peak_bytes();
    st.ms_update = stages::MsSince(t_publish);
    return st.ToJson();
  };
  HDMAP_ASSIGN_OR_RETURN(stages::Publication pub, stages::Publish(ctx, evidence, tracked, cache, summary));
  st.map_version = pub.map_version;
  st.report_id = pub.report_id;
  out.result.frames = std::move(log.frames);
  out.regions = std::move(pub.regions);
  out.changed_cells = std::move(pub.changed_cells);
  out.mask = std::move(evidence.mask);
  return out;
}

Status PipelineConfig::Validate() const {
  HDMAP_RETURN_IF_ERROR(registration.Validate());
  if (!(work_voxel_m >= 0) || !std::isfinite(work_voxel_m)) {
    return Status::InvalidArgument("pipeline config: work_voxel_m must be >= 0");
  }
  HDMAP_RETURN_IF_ERROR(dynamic.Validate());
  HDMAP_RETURN_IF_ERROR(change.Validate());
  if (cluster.connectivity != 6 && cluster.connectivity != 18 && cluster.connectivity != 26) {
    return Status::InvalidArgument("cluster: connectivity must be 6, 18 or 26");
  }
  HDMAP_RETURN_IF_ERROR(ledger.Validate());
  if (tile_cache_bytes == 0) return Status::InvalidArgument("pipeline config: tile_cache_bytes must be > 0");
  return Status::Ok();
}

std::string PipelineStats::ToJson() const {
  std::ostringstream o;
  o << "{\"frames_total\":" << frames_total << ",\"frames_accepted\":" << frames_accepted
    << ",\"frames_rejected\":" << frames_rejected << ",\"bootstrap_frames\":" << bootstrap_frames
    << ",\"points_read\":" << points_read << ",\"points_dynamic\":" << points_dynamic
    << ",\"points_merged\":" << points_merged << ",\"points_held\":" << points_held
    << ",\"points_withheld\":" << points_withheld << ",\"cells_withheld\":" << cells_withheld
    << ",\"tiles_updated\":" << tiles_updated << ",\"regions_created\":" << regions_created
    << ",\"regions_updated\":" << regions_updated << ",\"regions_confirmed\":" << regions_confirmed
    << ",\"regions_applied\":" << regions_applied << ",\"tile_cache_loads\":" << tile_cache_loads
    << ",\"tile_cache_evictions\":" << tile_cache_evictions << ",\"tile_cache_peak_bytes\":" << tile_cache_peak_bytes;
  if (!observer_json.empty()) o << "," << observer_json;
  o << ",\"already_applied\":" << (already_applied ? "true" : "false") << ",\"stage_ms\":{\"register\":" << ms_register
    << ",\"dynamic\":" << ms_dynamic << ",\"change\":" << ms_change << ",\"update\":" << ms_update << "}}";
  return o.str();
}

}  // namespace hdmap::workers
