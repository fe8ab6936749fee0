/// @file local_tile_cache.hpp
/// @brief A local, crash-safe cache of one map's tiles, kept fresh with FetchUpdatedTiles: only
/// tiles newer than the cached versions (plus deletions) are transferred.
///
/// Layout under `<dir>/<map_id>/`:
///  - `manifest.json`: {"format": "hdmap-tile-cache-1", "map_id", "profile" ("compact"|"exact"),
///    "map_version" (the watermark of the last sync), "tiles": [{"ix", "iy", "version",
///    "map_version", "hash", "bytes", "file"}]}
///  - `tiles/<ix>_<iy>_v<version>.tile`: the tile codec blob of that version.
/// Blob files are written (temp + fsync + rename) before the manifest that names them, and old
/// versions are removed only after the new manifest is in place, so a crash leaves at most
/// unreferenced files: a reader never sees a manifest naming a missing or different blob. Every
/// received blob is checked against its content hash (codec::ContentHash) and its header key.
///
/// @code
///   HDMAP_ASSIGN_OR_RETURN(LocalTileCache cache, LocalTileCache::Open("/var/cache/hdmap", "city"));
///   HDMAP_ASSIGN_OR_RETURN(SyncStats s, SyncTiles(*client, cache, region));
///   HDMAP_ASSIGN_OR_RETURN(std::string blob, cache.ReadBlob({3, -2}));
/// @endcode
/// Not thread-safe; one process per cache directory.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "hdmap/client/map_client.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/v1/geometry.pb.h"

namespace hdmap::client {

struct CachedTile {
  uint64_t version = 0;
  uint64_t map_version = 0;
  std::string hash;  ///< content hash of the blob
  uint64_t bytes = 0;
  std::string file;  ///< file name under tiles/
};

class LocalTileCache {
 public:
  /// Opens (creating) `<dir>/<map_id>`. `exact`: cache the exact profile instead of compact;
  /// a cache opened with the other profile is INVALID_ARGUMENT. Errors: UNAVAILABLE (I/O),
  /// DATA_LOSS (unreadable manifest).
  static Result<LocalTileCache> Open(const std::string& dir, const std::string& map_id, bool exact = false);

  const std::string& map_id() const { return map_id_; }
  bool exact() const { return exact_; }
  uint64_t map_version() const { return map_version_; }
  const std::map<core::TileKey, CachedTile>& tiles() const { return tiles_; }
  /// The held versions to send to FetchUpdatedTiles.
  std::vector<hdmap::v1::HeldTile> Held() const;

  /// Stages one update (writes the blob file, or marks a deletion). Errors: DATA_LOSS (hash or
  /// key mismatch), UNAVAILABLE (I/O). Nothing is visible until Save.
  Status Stage(const hdmap::v1::TileUpdate& update);
  /// Publishes the staged updates with the new watermark (manifest rename), then removes
  /// superseded files.
  Status Save(uint64_t map_version);
  /// The cached blob of a tile. Errors: NOT_FOUND, DATA_LOSS (hash mismatch).
  Result<std::string> ReadBlob(core::TileKey key) const;
  std::string TilePath(core::TileKey key) const;

 private:
  std::string root_;  // <dir>/<map_id>
  std::string map_id_;
  bool exact_ = false;
  uint64_t map_version_ = 0;
  std::map<core::TileKey, CachedTile> tiles_;
  std::vector<std::string> obsolete_;  // files to remove after the next Save
};

struct SyncStats {
  uint32_t fetched = 0;      ///< tiles downloaded
  uint32_t deleted = 0;      ///< tiles removed
  uint64_t bytes = 0;        ///< blob bytes downloaded
  uint64_t map_version = 0;  ///< the new watermark
  uint32_t cached = 0;       ///< tiles in the cache afterwards
};

/// FetchUpdatedTiles with the cache's held versions over `region` (unset: whole map), then
/// Save. The server sends only newer tiles and deletions.
Result<SyncStats> SyncTiles(MapClient& client, LocalTileCache& cache, const hdmap::v1::Region& region = {});

}  // namespace hdmap::client
