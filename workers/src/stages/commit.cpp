// Commit helpers shared by the publish stage, review apply and revert.
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/tile/tile_cells.hpp"
#include "hdmap/storage/tile_write.hpp"
#include "stages.hpp"

namespace hdmap::workers::stages {

std::vector<core::VoxelKey> CellKeys(const core::TrackedRegion& r) {
  std::vector<core::VoxelKey> keys;
  keys.reserve(r.cells.size());
  for (const auto& c : r.cells) keys.push_back(c.key);
  return keys;
}

std::string ReportIdOf(const std::string& map_id, const std::string& job_id) { return "rep:" + map_id + ":" + job_id; }

Result<std::vector<storage::TileWrite>> BuildTileWrites(
    MapSnapshot& cache, const core::TileConfig& tc, const std::string& map_id, const std::set<core::TileKey>& keys,
    const std::map<core::TileKey, core::Tile>& delta, const std::map<core::TileKey, core::Tile>& added,
    const RemovalMap& removals, const std::map<core::TileKey, std::vector<core::KeyedEvidence>>& evidence,
    uint64_t* points_merged) {
  const double eres = tc.evidence_resolution;
  std::vector<storage::TileWrite> out;
  for (const auto& k : keys) {
    HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> base, cache.Get(k));
    core::Tile t = base ? *base : core::Tile(k, tc);
    auto rit = removals.find(k);
    if (rit != removals.end()) {
      for (const core::TrackedRegion* r : rit->second) {
        HDMAP_RETURN_IF_ERROR(
            core::TakeCells(&t, core::NdtKeysOfCells(CellKeys(*r), eres, tc.ndt_resolutions), nullptr).status());
      }
    }
    auto dit = delta.find(k);
    if (dit != delta.end()) {
      if (points_merged) {
        for (const auto& c : dit->second.SortedCells(0)) *points_merged += c.stats.count;
      }
      HDMAP_RETURN_IF_ERROR(t.Merge(dit->second));
    }
    auto ait = added.find(k);
    if (ait != added.end()) HDMAP_RETURN_IF_ERROR(t.Merge(ait->second));
    auto eit = evidence.find(k);
    if (eit != evidence.end()) {
      for (const auto& e : eit->second) {
        if (t.Owns(e.key, eres)) HDMAP_RETURN_IF_ERROR(t.AddEvidence(e.key, e.cell));
      }
    }
    HDMAP_ASSIGN_OR_RETURN(storage::TileWrite w, storage::EncodeTileWrite(t, map_id, cache.VersionOf(k)));
    out.push_back(std::move(w));
  }
  return out;
}

Result<uint64_t> CommitRebuilding(const PipelineInput& in, size_t cache_bytes, storage::JobCommit* commit,
                                  const BuildWritesFn& build) {
  return RetryConflicts<uint64_t>([&](int attempt) -> Result<uint64_t> {
    if (attempt > 0) {
      HDMAP_ASSIGN_OR_RETURN(MapSnapshot fresh, MapSnapshot::Open(in.stores.tiles, in.map, cache_bytes));
      HDMAP_ASSIGN_OR_RETURN(commit->tiles, build(fresh));
    }
    return in.stores.tiles->CommitJob(*commit);
  });
}

Status CollectApplication(const core::TrackedRegion& r, std::map<core::TileKey, core::Tile> held, double eres,
                          const core::TileGrid& grid, RegionPayload* pl, std::map<core::TileKey, core::Tile>* added,
                          RemovalMap* removals) {
  for (auto& [k, t] : held) HDMAP_RETURN_IF_ERROR(core::MergeTileInto(k, std::move(t), added));
  if (r.type != core::ChangeType::kAdded) {
    for (const auto& c : r.cells) (*removals)[grid.KeyOf(core::VoxelCentre(c.key, eres))].push_back(&r);
  }
  pl->applied = true;
  pl->held_tiles.clear();
  return Status::Ok();
}

Result<std::map<core::TileKey, core::Tile>> DecodeHeld(const RegionPayload& pl) {
  std::map<core::TileKey, core::Tile> held;
  for (const auto& [k, blob] : pl.held_tiles) {
    auto d = codec::DecodeTile(blob);
    if (!d.ok()) return d.status().WithContext("held evidence of region " + std::to_string(pl.region.id));
    held.emplace(k, std::move(d->tile));
  }
  return held;
}

}  // namespace hdmap::workers::stages
