#include "hdmap/workers/map_snapshot.hpp"

#include "hdmap/codec/tile_codec.hpp"

namespace hdmap::workers {

size_t EstimateTileBytes(const core::Tile& tile) {
  // Per NDT cell: VoxelStats (count + 3 + 6 doubles), its key and the index grid's share;
  // per evidence cell: counts, time, key and grid share. Plus the fixed part of a tile.
  constexpr size_t kNdtCell = 8 * 10 + 12 + 16, kEvidenceCell = 16 + 12 + 8, kFixed = 4096;
  size_t bytes = kFixed + tile.NumEvidence() * kEvidenceCell;
  for (size_t l = 0; l < tile.num_layers(); ++l) bytes += tile.NumCells(l) * kNdtCell;
  return bytes;
}

Result<MapSnapshot> MapSnapshot::Open(std::shared_ptr<storage::TileStore> store, const storage::MapInfo& map,
                                      size_t max_bytes) {
  if (!store) return Status::InvalidArgument("tile cache: no tile store");
  MapSnapshot c;
  c.store_ = std::move(store);
  c.map_id_ = map.map_id;
  c.max_bytes_ = max_bytes;
  HDMAP_ASSIGN_OR_RETURN(storage::MapInfo current, c.store_->GetMap(map.map_id));
  c.map_version_ = current.map_version;
  if (c.map_version_ > 0) {
    storage::TileQuery q;
    q.map_id = map.map_id;
    q.at_map_version = c.map_version_;
    HDMAP_ASSIGN_OR_RETURN(std::vector<storage::TileVersionInfo> tiles, c.store_->ListTiles(q));
    for (const auto& t : tiles) {
      if (!t.deleted) c.versions_[t.key] = t.version;
    }
  }
  return c;
}

uint64_t MapSnapshot::VersionOf(core::TileKey key) const {
  auto it = versions_.find(key);
  return it == versions_.end() ? 0 : it->second;
}

Result<std::shared_ptr<const core::Tile>> MapSnapshot::Get(core::TileKey key) {
  auto vit = versions_.find(key);
  if (vit == versions_.end()) return std::shared_ptr<const core::Tile>();
  auto rit = resident_.find(key);
  if (rit != resident_.end()) {
    lru_.splice(lru_.begin(), lru_, rit->second.lru);
    return rit->second.tile;
  }
  HDMAP_ASSIGN_OR_RETURN(std::string blob, store_->ReadTileBlob(map_id_, key, vit->second, 1));
  auto decoded = codec::DecodeTile(blob);
  if (!decoded.ok()) {
    return Status::DataLoss("tile (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) + ") v" +
                            std::to_string(vit->second) + ": " + decoded.status().message());
  }
  auto tile = std::make_shared<const core::Tile>(std::move(decoded->tile));
  ++loads_;
  lru_.push_front(key);
  Entry e;
  e.tile = tile;
  e.bytes = EstimateTileBytes(*tile);
  e.lru = lru_.begin();
  bytes_ += e.bytes;
  resident_.emplace(key, std::move(e));
  Evict();
  peak_ = std::max(peak_, bytes_);
  return tile;
}

void MapSnapshot::Evict() {
  // Never evict the tile just loaded (the front), even when it alone exceeds the bound.
  while (bytes_ > max_bytes_ && lru_.size() > 1) {
    const core::TileKey victim = lru_.back();
    lru_.pop_back();
    auto it = resident_.find(victim);
    bytes_ -= it->second.bytes;
    resident_.erase(it);
    ++evictions_;
  }
}

}  // namespace hdmap::workers
