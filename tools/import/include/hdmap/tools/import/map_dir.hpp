/// @file map_dir.hpp
/// @brief Map directories: a tiled NDT map on disk (docs/formats.md, "Map directories"), the
/// output of `hdmapctl map build` and `hdmapctl import autoware` and the input of `map export`.
///
/// Layout:
/// @code
///   DIR/map.yaml                 map id, tile size, NDT layer resolutions, evidence resolution,
///                                the map frame's name, and the list of tiles (key, size, XXH3)
///   DIR/map_projector_info.yaml  the map frame ↔ WGS84, in Autoware's format (map_projector_yaml.hpp)
///   DIR/tiles/<ix>_<iy>.tile     one exact-profile tile blob each (hdmap/codec/tile_codec.hpp)
/// @endcode
/// Frames and units: the map frame is metric (x east-ish, y north-ish, z up for geo-referenced
/// maps; any fixed right-handed frame for projector type Local); tile (ix, iy) covers
/// [ix·s, (ix+1)·s) × [iy·s, (iy+1)·s) metres (core/tile/tile.hpp).
///
/// Writing (MapDirWriter): every file goes through a temporary file and a rename, so no reader
/// ever sees a half-written file. map.yaml is written last and is the commit point: a directory
/// without it (a build that crashed or failed) is not a map directory, and MapDir::Open refuses
/// it. A tile may be written several times during a build (a bounded cache spilling tiles,
/// tile_accumulator.hpp); map.yaml lists the last version.
///
/// Reading (MapDir): map.yaml is parsed strictly (unknown keys, wrong types, bad values:
/// INVALID_ARGUMENT naming the key). Each tile is checked on load against its listing (size and
/// XXH3 content hash) before decoding, then decoded with the codec's own validation, and its
/// header (map id, key, tile size, layers) must match map.yaml: a mismatch is DATA_LOSS.
///
/// This is file I/O on top of the codec and hdmap_mapmeta (Autoware's projector file), hence a
/// tools/ library; the server keeps tiles in its own store.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/core/ndt/ndt_map.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::tools {

inline constexpr const char* kMapYamlFileName = "map.yaml";
inline constexpr const char* kMapTilesDirName = "tiles";
inline constexpr const char* kMapDirFormat = "hdmap-map-dir";
inline constexpr int kMapDirFormatVersion = 1;

/// What map.yaml says about the map (besides the tile list).
struct MapDirInfo {
  std::string map_id;             ///< non-empty, ≤ 255 bytes (the tile codec's limit)
  core::TileConfig tiles;         ///< tile size (m), NDT layer resolutions (m, coarse first), evidence resolution (m)
  core::ProjectorInfo projector;  ///< the map frame ↔ WGS84; projector type Local = not geo-referenced
  std::string frame;              ///< name of the map frame (e.g. the source log's local_frame); may be empty
  std::string source;             ///< free text: what built the map (command, inputs)
};

/// One tile listed in map.yaml.
struct MapTileEntry {
  core::TileKey key;
  uint64_t bytes = 0;  ///< size of the tile file
  std::string xxh3;    ///< codec::ContentHash of the file (16 hex digits)
};

/// File name of a tile inside DIR/tiles: "<ix>_<iy>.tile" (decimal, '-' for negative keys).
std::string TileFileName(core::TileKey key);

struct MapDirWriterOptions {
  /// Replace an existing map directory: its map.yaml is removed first (so a crash leaves no valid
  /// but wrong map), then its DIR/tiles/*.tile files. Without it, ALREADY_EXISTS if DIR/map.yaml
  /// exists or DIR/tiles holds tile files.
  bool overwrite = false;
  bool sync = true;  ///< fsync files and directories (off only for throwaway maps)
};

/// Writes a map directory. Not thread-safe.
class MapDirWriter {
 public:
  /// Creates DIR and DIR/tiles as needed. INVALID_ARGUMENT for a bad info (empty or long map id,
  /// invalid tile config or projector), ALREADY_EXISTS (see MapDirWriterOptions::overwrite),
  /// UNAVAILABLE for file-system errors.
  static Result<std::unique_ptr<MapDirWriter>> Create(const std::string& dir, const MapDirInfo& info,
                                                      const MapDirWriterOptions& options = {});
  ~MapDirWriter();
  MapDirWriter(const MapDirWriter&) = delete;
  MapDirWriter& operator=(const MapDirWriter&) = delete;

  /// Encodes `tile` (exact profile) and writes DIR/tiles/<ix>_<iy>.tile atomically, replacing an
  /// earlier write of the same key. INVALID_ARGUMENT if its config differs from info().tiles;
  /// FAILED_PRECONDITION after Finish.
  Status WriteTile(const core::Tile& tile);
  /// Reads back (and decodes) a tile written earlier. NOT_FOUND if none was.
  Result<core::Tile> ReadTile(core::TileKey key) const;
  bool HasTile(core::TileKey key) const;
  /// Removes a tile written earlier (e.g. one that became empty). No-op if absent.
  Status RemoveTile(core::TileKey key);
  /// Writes map_projector_info.yaml, then map.yaml (the commit point), and syncs the directory.
  /// Later writes fail with FAILED_PRECONDITION.
  Status Finish();

  const std::string& path() const { return dir_; }
  const MapDirInfo& info() const { return info_; }
  size_t num_tiles() const { return entries_.size(); }
  /// Total bytes of the tile files written (last versions).
  uint64_t tile_bytes() const;
  /// Tile writes so far, rewrites included.
  uint64_t writes() const { return writes_; }

 private:
  MapDirWriter(std::string dir, MapDirInfo info, MapDirWriterOptions options)
      : dir_(std::move(dir)), info_(std::move(info)), options_(options) {}
  std::string TilePath(core::TileKey key) const;

  std::string dir_;
  MapDirInfo info_;
  MapDirWriterOptions options_;
  std::vector<MapTileEntry> entries_;  // sorted by key
  uint64_t writes_ = 0;
  bool finished_ = false;
};

struct MapDirReadOptions {
  uint64_t max_yaml_bytes = 64ull << 20;  ///< map.yaml larger than this is refused
  uint64_t max_tiles = 10000000;          ///< more listed tiles are refused
  codec::DecodeOptions decode;            ///< limits for each tile blob
};

/// A map directory opened for reading. Cheap to copy; thread-safe (const, reads files on demand).
class MapDir {
 public:
  /// Reads DIR/map.yaml and DIR/map_projector_info.yaml. NOT_FOUND (no DIR or no map.yaml: "not a
  /// map directory (no map.yaml)"), INVALID_ARGUMENT (bad content, naming the key), UNIMPLEMENTED
  /// (a newer format_version).
  static Result<MapDir> Open(const std::string& dir, const MapDirReadOptions& options = {});

  const std::string& path() const { return dir_; }
  const MapDirInfo& info() const { return info_; }
  /// Listed tiles, sorted by key.
  const std::vector<MapTileEntry>& tiles() const { return tiles_; }
  bool Contains(core::TileKey key) const;
  /// Loads one tile: NOT_FOUND if not listed or its file is missing; DATA_LOSS if the file's size
  /// or hash differs from the listing, the blob does not decode, or its header contradicts map.yaml.
  Result<core::Tile> LoadTile(core::TileKey key) const;
  /// Listed tiles overlapping the x/y box [min, max] (map frame, m), sorted by key.
  Result<std::vector<core::Tile>> LoadTilesInBox(double min_x, double min_y, double max_x, double max_y) const;
  Result<std::vector<core::Tile>> LoadAllTiles() const;

 private:
  std::string dir_;
  MapDirInfo info_;
  std::vector<MapTileEntry> tiles_;
  MapDirReadOptions options_;
};

/// The multi-resolution NDT target over tiles lives in core (core::NdtPyramidFromTiles).
using core::NdtPyramidFromTiles;

/// The map.yaml text for `info` and `tiles` (exposed for tests and tools). Deterministic.
std::string MapYamlText(const MapDirInfo& info, const std::vector<MapTileEntry>& tiles);
/// Parses map.yaml text. `projector` is not in map.yaml and is left at its default. Errors as Open.
Status ParseMapYaml(const std::string& text, MapDirInfo* info, std::vector<MapTileEntry>* tiles,
                    uint64_t max_tiles = 10000000);

}  // namespace hdmap::tools
