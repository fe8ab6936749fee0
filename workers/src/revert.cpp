// Revert jobs: an applied job's contribution subtracted from the latest tiles in a new map
// version (core::WithoutContribution per tile it wrote).
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/tile/tile_cells.hpp"
#include "hdmap/storage/tile_write.hpp"
#include "hdmap/workers/pipeline.hpp"
#include "stages/stages.hpp"

namespace hdmap::workers {
namespace {

// A tile version's content as a Tile (an empty tile for a deletion marker or version 0).
Result<core::Tile> TileAtVersion(const PipelineInput& in, core::TileKey key, uint64_t version) {
  const core::TileConfig& tc = in.map.tile_config;
  if (version == 0) return core::Tile(key, tc);
  HDMAP_ASSIGN_OR_RETURN(storage::TileVersionInfo info, in.stores.tiles->GetTileInfo(in.map.map_id, key, version));
  if (info.deleted) return core::Tile(key, tc);
  HDMAP_ASSIGN_OR_RETURN(std::string blob, in.stores.tiles->ReadTileBlob(in.map.map_id, key, version, 1));
  auto d = codec::DecodeTile(blob);
  if (!d.ok()) {
    return Status::DataLoss("tile (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) + ") v" +
                            std::to_string(version) + ": " + d.status().message());
  }
  return std::move(d->tile);
}

// The target's contribution to one tile: the tile just before its version and at it.
struct Contribution {
  core::TileKey key;
  core::Tile before, after;
};

}  // namespace

Result<PipelineOutput> RevertJob(const PipelineInput& input, const std::string& target_job_id,
                                 const PipelineConfig& config, const ProgressFn& progress_fn) {
  PipelineOutput out;
  PipelineStats& st = out.result.stats;
  const stages::ProgressReporter progress(progress_fn);
  HDMAP_RETURN_IF_ERROR(progress.Report("revert", 0, 0));
  HDMAP_ASSIGN_OR_RETURN(st.already_applied, input.stores.tiles->IsJobApplied(input.map.map_id, input.job_id));
  if (st.already_applied) return out;
  if (target_job_id == input.job_id) return Status::InvalidArgument("a job cannot revert itself");
  auto written = input.stores.tiles->JobTiles(input.map.map_id, target_job_id);
  if (!written.ok()) {
    if (written.status().code() == StatusCode::kNotFound) {
      return Status::FailedPrecondition("nothing to revert: " + written.status().message());
    }
    return written.status();
  }
  const auto t0 = std::chrono::steady_clock::now();
  // Both versions are loaded once; only the latest tiles are re-read when another job commits in
  // between.
  std::vector<Contribution> contributions;
  for (const storage::TileVersionInfo& v : *written) {
    HDMAP_ASSIGN_OR_RETURN(core::Tile before, TileAtVersion(input, v.key, v.version - 1));
    HDMAP_ASSIGN_OR_RETURN(core::Tile after, TileAtVersion(input, v.key, v.version));
    contributions.push_back({v.key, std::move(before), std::move(after)});
    if (contributions.size() % 10 == 0) {
      HDMAP_RETURN_IF_ERROR(progress.Report("revert", contributions.size(), written->size()));
    }
  }
  const stages::BuildWritesFn build = [&](MapSnapshot& cache) -> Result<std::vector<storage::TileWrite>> {
    std::vector<storage::TileWrite> writes;
    for (const Contribution& c : contributions) {
      HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> latest, cache.Get(c.key));
      auto t =
          core::WithoutContribution(latest ? *latest : core::Tile(c.key, input.map.tile_config), c.before, c.after);
      if (!t.ok()) {
        return Status::FailedPrecondition("cannot revert job " + target_job_id + " in tile (" +
                                          std::to_string(c.key.ix) + ", " + std::to_string(c.key.iy) +
                                          "): a later job removed part of what it contributed (" +
                                          t.status().message() + "); revert the later jobs first");
      }
      if (core::IsEmptyTile(*t)) {
        if (!latest) continue;  // nothing there, nothing to write
        storage::TileWrite w;
        w.key = c.key;
        w.base_version = cache.VersionOf(c.key);
        w.deleted = true;
        writes.push_back(std::move(w));
        continue;
      }
      HDMAP_ASSIGN_OR_RETURN(storage::TileWrite w,
                             storage::EncodeTileWrite(*t, input.map.map_id, cache.VersionOf(c.key)));
      writes.push_back(std::move(w));
    }
    return writes;
  };
  HDMAP_ASSIGN_OR_RETURN(MapSnapshot cache, MapSnapshot::Open(input.stores.tiles, input.map, config.tile_cache_bytes));
  storage::JobCommit commit;
  commit.map_id = input.map.map_id;
  commit.job_id = input.job_id;
  HDMAP_ASSIGN_OR_RETURN(commit.tiles, build(cache));
  HDMAP_RETURN_IF_ERROR(progress.Report("commit", written->size(), written->size()));
  HDMAP_ASSIGN_OR_RETURN(st.map_version, stages::CommitRebuilding(input, config.tile_cache_bytes, &commit, build));
  st.tiles_updated = commit.tiles.size();
  st.ms_update = stages::MsSince(t0);
  return out;
}

}  // namespace hdmap::workers
