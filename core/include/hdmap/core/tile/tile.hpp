/// @file tile.hpp
/// @brief Map tiles: square cells of the map frame holding NDT layers and an evidence layer.
///
/// The map frame is cut into square tiles of `tile_size` metres (default 64 m) keyed by integer
/// (ix, iy): tile (ix, iy) spans [ix·s, (ix+1)·s) × [iy·s, (iy+1)·s) in x/y, all heights. Voxels
/// are keyed globally (VoxelKey = floor(p / resolution)), so a voxel belongs to exactly one tile
/// when the resolution divides the tile size (checked by TileConfig::Validate).
///
/// A Tile holds:
///  - one **NDT layer** per configured resolution (default 2.0 m and 1.0 m): per voxel the
///    Gaussian sufficient statistics (VoxelStats, relative to the voxel's centre);
///  - an **evidence layer** (default 0.5 m): per voxel hit and miss (seen-through) counts and
///    the last time it was observed. Counts, not clamped log-odds, so they merge in any order;
///  - **provenance**: which jobs (drive logs) contributed, with how many observations each.
/// Layers are OpenVDB Int32 index grids over a packed cell array (pimpl; OpenVDB stays out of
/// this header). Updates are O(1) per point; Merge/Subtract are associative and commutative
/// (counts exactly, moments to rounding), so deltas from concurrent jobs apply in any order.
///
/// Thread safety: a Tile is a value; const methods may run concurrently, mutation needs
/// exclusive access. Determinism: iteration order of `SortedCells` is by key.
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "hdmap/core/ndt/ndt_map.hpp"
#include "hdmap/core/ndt/voxel_stats.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::core {

struct TileKey {
  int32_t ix = 0, iy = 0;
  bool operator==(const TileKey& o) const { return ix == o.ix && iy == o.iy; }
  bool operator!=(const TileKey& o) const { return !(*this == o); }
  bool operator<(const TileKey& o) const { return ix != o.ix ? ix < o.ix : iy < o.iy; }
};

struct TileConfig {
  double tile_size = 64.0;                           ///< tile edge (m)
  std::vector<double> ndt_resolutions = {2.0, 1.0};  ///< NDT layer voxel sizes (m), coarse first
  double evidence_resolution = 0.5;                  ///< evidence layer voxel size (m)
  /// OK when every resolution divides tile_size (voxels never straddle tiles) and all are > 0.
  Status Validate() const;
};

/// Tile keying of the map frame.
class TileGrid {
 public:
  explicit TileGrid(double tile_size = 64.0) : size_(tile_size) {}
  double tile_size() const { return size_; }
  TileKey KeyOf(double x, double y) const;
  TileKey KeyOf(const Vec3& p) const { return KeyOf(p.x(), p.y()); }
  /// South-west corner of the tile (z = 0), map frame.
  Vec3 Origin(TileKey k) const { return {k.ix * size_, k.iy * size_, 0.0}; }
  /// Tiles within Chebyshev distance `radius` of k, excluding k, sorted.
  std::vector<TileKey> Neighbors(TileKey k, int radius = 1) const;
  /// Tiles overlapping the x/y box [min, max] (inclusive), sorted.
  std::vector<TileKey> KeysInBox(double min_x, double min_y, double max_x, double max_y) const;

 private:
  double size_;
};

struct EvidenceCell {
  uint32_t hits = 0;             ///< rays that ended in this voxel
  uint32_t misses = 0;           ///< rays that passed through it
  int64_t last_observed_ns = 0;  ///< latest observation time (ns since the Unix epoch)
  void Merge(const EvidenceCell& o) {
    hits += o.hits;
    misses += o.misses;
    last_observed_ns = std::max(last_observed_ns, o.last_observed_ns);
  }
  bool operator==(const EvidenceCell& o) const {
    return hits == o.hits && misses == o.misses && last_observed_ns == o.last_observed_ns;
  }
};

struct KeyedEvidence {
  VoxelKey key;
  EvidenceCell cell;
};

class Tile {
 public:
  /// An empty tile. `config` must be valid (TileConfig::Validate).
  Tile(TileKey key, const TileConfig& config);
  ~Tile();
  Tile(const Tile& other);
  Tile& operator=(const Tile& other);
  Tile(Tile&&) noexcept;
  Tile& operator=(Tile&&) noexcept;

  TileKey key() const { return key_; }
  const TileConfig& config() const { return config_; }
  size_t num_layers() const { return config_.ndt_resolutions.size(); }

  /// Adds map-frame points to every NDT layer; points outside this tile's square are skipped
  /// and counted in the return value. Non-finite points are skipped too. `observations` of
  /// `job_id` grow by the number of points added.
  size_t InsertPoints(const Points& map_points, const std::string& job_id);
  /// Adds statistics to one voxel of one layer (key must lie in this tile).
  Status AddStats(size_t layer, const VoxelKey& key, const VoxelStats& stats);
  /// Adds many cells to one layer (a decoder's bulk path: one accessor for all). All or nothing:
  /// INVALID_ARGUMENT, and nothing added, if any key lies outside this tile.
  Status AddStats(size_t layer, const std::vector<KeyedStats>& cells);
  /// Adds evidence to one evidence voxel (key must lie in this tile).
  Status AddEvidence(const VoxelKey& key, const EvidenceCell& cell);
  void AddProvenance(const std::string& job_id, uint64_t observations);

  /// this += other. Errors: FAILED_PRECONDITION if keys or configs differ.
  Status Merge(const Tile& other);
  /// this -= other (undo a previous Merge). Errors as Merge, and FAILED_PRECONDITION if other
  /// holds more than this in some voxel or job (nothing is changed then).
  Status Subtract(const Tile& other);

  /// Cells of a layer sorted by key (only voxels with count > 0).
  std::vector<KeyedStats> SortedCells(size_t layer) const;
  std::vector<KeyedEvidence> SortedEvidence() const;
  const std::map<std::string, uint64_t>& provenance() const { return provenance_; }
  size_t NumCells(size_t layer) const;
  size_t NumEvidence() const;
  /// Stats of one voxel (nullptr if absent).
  const VoxelStats* FindStats(size_t layer, const VoxelKey& key) const;
  const EvidenceCell* FindEvidence(const VoxelKey& key) const;
  /// Does this voxel (at `resolution`) belong to this tile?
  bool Owns(const VoxelKey& key, double resolution) const;
  /// An NdtMap of one layer (for registration). Errors as NdtMap::FromStats.
  Result<NdtMap> ToNdtMap(size_t layer, const NdtMapConfig& base = {}) const;
  /// Same content (keys, counts, moments bit for bit, evidence, provenance)?
  bool Equals(const Tile& other) const;

 private:
  struct Impl;
  TileKey key_;
  TileConfig config_;
  std::unique_ptr<Impl> impl_;
  std::map<std::string, uint64_t> provenance_;
};

/// Splits map-frame points into tiles (creating them as needed) and inserts them.
void InsertIntoTiles(const Points& map_points, const std::string& job_id, const TileConfig& config,
                     std::map<TileKey, Tile>* tiles);

/// An NdtMap at `layer` over several tiles (e.g. the tiles around a predicted pose).
Result<NdtMap> NdtMapFromTiles(const std::vector<const Tile*>& tiles, size_t layer, const NdtMapConfig& base = {});

/// A multi-resolution NDT target over `tiles`: one level per NDT layer, coarse to fine (the layers
/// of TileConfig::ndt_resolutions sorted coarse first). Errors as NdtMapFromTiles; INVALID_ARGUMENT
/// for no tiles.
Result<NdtPyramid> NdtPyramidFromTiles(const std::vector<const Tile*>& tiles, const NdtMapConfig& base = {});

}  // namespace hdmap::core
