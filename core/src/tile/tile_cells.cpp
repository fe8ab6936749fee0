#include "hdmap/core/tile/tile_cells.hpp"

namespace hdmap::core {

std::vector<VoxelKeySet> NdtKeysOfCells(const std::vector<VoxelKey>& cells, double evidence_res,
                                        const std::vector<double>& layers) {
  std::vector<VoxelKeySet> out;
  for (double r : layers) {
    out.push_back(MakeVoxelKeySet());
    for (const auto& c : cells) out.back().insert(KeyOfPoint(VoxelCentre(c, evidence_res), r));
  }
  return out;
}

Result<bool> TakeCells(Tile* tile, const std::vector<VoxelKeySet>& keys, std::optional<Tile>* taken) {
  Tile minus(tile->key(), tile->config());
  bool any = false;
  for (size_t l = 0; l < tile->num_layers() && l < keys.size(); ++l) {
    const double r = tile->config().ndt_resolutions[l];
    for (const auto& k : keys[l]) {
      if (!tile->Owns(k, r)) continue;
      const VoxelStats* s = tile->FindStats(l, k);
      if (!s || s->count == 0) continue;
      HDMAP_RETURN_IF_ERROR(minus.AddStats(l, k, *s));
      any = true;
    }
  }
  if (!any) return false;
  HDMAP_RETURN_IF_ERROR(tile->Subtract(minus));
  if (taken) {
    if (!*taken) taken->emplace(tile->key(), tile->config());
    HDMAP_RETURN_IF_ERROR((*taken)->Merge(minus));
  }
  return true;
}

Status MergeTileInto(const TileKey& key, Tile tile, std::map<TileKey, Tile>* tiles) {
  auto it = tiles->find(key);
  if (it == tiles->end()) {
    tiles->emplace(key, std::move(tile));
    return Status::Ok();
  }
  return it->second.Merge(tile);
}

Result<Tile> WithoutContribution(const Tile& latest, const Tile& before, const Tile& after) {
  Tile t = latest;
  HDMAP_RETURN_IF_ERROR(t.Merge(before));
  if (Status s = t.Subtract(after); !s.ok()) return Status::FailedPrecondition(s.message());
  return t;
}

bool IsEmptyTile(const Tile& t) {
  for (size_t l = 0; l < t.num_layers(); ++l) {
    if (t.NumCells(l) > 0) return false;
  }
  return t.NumEvidence() == 0 && t.provenance().empty();
}

}  // namespace hdmap::core
