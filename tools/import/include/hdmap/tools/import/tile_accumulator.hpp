/// @file tile_accumulator.hpp
/// @brief TileAccumulator: inserts map-frame points into the tiles of a map directory being
/// written, with a bounded number of tiles in memory.
///
/// Tiles are created on first use. Before a tile is brought into memory while `max_resident_tiles`
/// are there, the least recently used ones are written to the map directory (exact profile,
/// MapDirWriter::WriteTile) and dropped; a later insert into, or query of, such a tile reads it
/// back first. Insert fills one tile at a time, so it never needs more than the bound;
/// TilesInBox needs every tile of its box at once and may exceed the bound by that much. Because tile
/// statistics are sums, the final tiles are identical (bit for bit) to building everything in
/// memory: spilling changes memory use, never the result. Memory is therefore bounded by
/// max(max_resident_tiles, tiles of one TilesInBox box) tiles plus the caller's points, however
/// long the input.
///
/// Points are in the map frame (m); provenance of every inserted point is the given job id.
/// Evidence (AddEvidence) goes into the same tiles under the same bound.
/// Not thread-safe.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/tools/import/map_dir.hpp"

namespace hdmap::tools {

class TileAccumulator {
 public:
  /// `writer` must outlive the accumulator; its info().tiles is the tile config. max_resident_tiles ≥ 1.
  TileAccumulator(MapDirWriter* writer, size_t max_resident_tiles);

  /// Inserts finite map-frame points (non-finite ones are skipped). Returns the number inserted.
  Result<size_t> Insert(const core::Points& map_points, const std::string& job_id);
  /// Adds evidence cells (keys at the tile config's evidence resolution; several entries for one
  /// key add up) to their tiles, one tile at a time as Insert, creating tiles as needed. With
  /// `misses_need_points`, entries without hits whose finest-NDT-layer voxel holds no point are
  /// dropped. Returns the number of entries added.
  Result<size_t> AddEvidence(const std::vector<core::KeyedEvidence>& cells, bool misses_need_points);
  /// The existing tiles (in memory or spilled, which are read back) overlapping the x/y box
  /// [min, max]. The pointers stay valid until the next Insert or TilesInBox call.
  Result<std::vector<const core::Tile*>> TilesInBox(double min_x, double min_y, double max_x, double max_y);
  /// Does the tile exist (in memory or in the directory)? Loads nothing.
  bool Exists(core::TileKey key) const { return resident_.count(key) || writer_->HasTile(key); }
  /// Writes every modified tile in memory to the map directory (call before MapDirWriter::Finish).
  Status Flush();

  size_t resident_tiles() const { return resident_.size(); }
  size_t peak_resident_tiles() const { return peak_resident_; }
  /// Tiles that exist (in memory or in the directory).
  size_t total_tiles() const;
  uint64_t spills() const { return spills_; }    ///< tiles written out to make room
  uint64_t reloads() const { return reloads_; }  ///< tiles read back

 private:
  struct Entry {
    core::Tile tile;
    uint64_t last_use = 0;
    bool dirty = false;
  };
  // Brings `key` into memory (reloading a spilled tile, or creating it when `create`); nullptr if
  // it does not exist and !create.
  Result<Entry*> Get(core::TileKey key, bool create);
  // Spills least recently used tiles (not those used at the current tick) until a new one fits.
  Status MakeRoom();

  MapDirWriter* writer_;
  size_t max_resident_;
  core::TileGrid grid_;
  std::map<core::TileKey, Entry> resident_;
  uint64_t tick_ = 0;
  size_t peak_resident_ = 0;
  uint64_t spills_ = 0, reloads_ = 0;
};

}  // namespace hdmap::tools
