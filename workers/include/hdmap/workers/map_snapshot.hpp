/// @file map_snapshot.hpp
/// @brief One job's view of a map: the map as of one map version, its tiles in a bounded LRU cache
/// (a snapshot taken when the cache is created, so a job sees one consistent map even while other
/// jobs commit), tiles read from the TileStore (exact profile) and decoded on first use.
///
/// Bound: the estimated heap size of the resident tiles (cells × bytes per cell) stays at or
/// below `max_bytes` except while one tile larger than the bound is in use; least recently used
/// tiles are evicted first. Tiles handed out are shared_ptrs, so an evicted tile stays valid for
/// whoever holds it. Not thread-safe (one job, one thread).
#pragma once

#include <cstdint>
#include <list>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::workers {

/// Estimated heap bytes of a decoded tile (measured layout: per NDT cell its statistics, key and
/// index-grid share; per evidence cell the same for the counts).
size_t EstimateTileBytes(const core::Tile& tile);

class MapSnapshot {
 public:
  /// Snapshot of the map's tiles at its current map version. Errors: the store's.
  static Result<MapSnapshot> Open(std::shared_ptr<storage::TileStore> store, const storage::MapInfo& map,
                                  size_t max_bytes);

  /// The tile at `key`, or nullptr when the map has no such tile. Errors: DATA_LOSS (corrupt blob).
  Result<std::shared_ptr<const core::Tile>> Get(core::TileKey key);
  bool Exists(core::TileKey key) const { return versions_.count(key) > 0; }
  /// The snapshot's tile versions (0 when absent).
  uint64_t VersionOf(core::TileKey key) const;
  uint64_t map_version() const { return map_version_; }
  const std::map<core::TileKey, uint64_t>& versions() const { return versions_; }

  size_t resident_bytes() const { return bytes_; }
  size_t peak_bytes() const { return peak_; }
  uint64_t loads() const { return loads_; }
  uint64_t evictions() const { return evictions_; }

 private:
  MapSnapshot() = default;
  void Evict();
  std::shared_ptr<storage::TileStore> store_;
  std::string map_id_;
  size_t max_bytes_ = 0;
  uint64_t map_version_ = 0;
  std::map<core::TileKey, uint64_t> versions_;
  struct Entry {
    std::shared_ptr<const core::Tile> tile;
    size_t bytes = 0;
    std::list<core::TileKey>::iterator lru;
  };
  std::map<core::TileKey, Entry> resident_;
  std::list<core::TileKey> lru_;  // front = most recently used
  size_t bytes_ = 0, peak_ = 0;
  uint64_t loads_ = 0, evictions_ = 0;
};

}  // namespace hdmap::workers
