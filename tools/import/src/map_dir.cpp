#include "hdmap/tools/import/map_dir.hpp"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <set>

#include "file_util.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using internal::FormatDouble;
using internal::JoinPath;
using internal::YamlQuote;

constexpr size_t kMaxMapIdBytes = 255;
constexpr size_t kMaxTextBytes = 64 * 1024;  // frame, source

bool SameConfig(const core::TileConfig& a, const core::TileConfig& b) {
  return a.tile_size == b.tile_size && a.ndt_resolutions == b.ndt_resolutions &&
         a.evidence_resolution == b.evidence_resolution;
}

std::string ConfigText(const core::TileConfig& c) {
  std::string s = "tile_size " + FormatDouble(c.tile_size) + ", ndt_resolutions [";
  for (size_t i = 0; i < c.ndt_resolutions.size(); ++i) s += (i ? ", " : "") + FormatDouble(c.ndt_resolutions[i]);
  return s + "], evidence_resolution " + FormatDouble(c.evidence_resolution);
}

Status ValidateInfo(const MapDirInfo& info) {
  if (info.map_id.empty()) return Status::InvalidArgument("map_id must not be empty");
  if (info.map_id.size() > kMaxMapIdBytes) return Status::InvalidArgument("map_id is longer than 255 bytes");
  if (info.frame.size() > kMaxTextBytes || info.source.size() > kMaxTextBytes) {
    return Status::InvalidArgument("frame / source text longer than 64 KiB");
  }
  HDMAP_RETURN_IF_ERROR(info.tiles.Validate().WithContext("tile config"));
  return core::ValidateProjectorInfo(info.projector).WithContext("projector");
}

bool IsHex16(const std::string& s) {
  if (s.size() != 16) return false;
  return std::all_of(s.begin(), s.end(), [](char c) { return std::isxdigit(static_cast<unsigned char>(c)); });
}

// --- strict YAML helpers (yaml-cpp exceptions never escape) ---------------------------------

Status Bad(const std::string& key, const std::string& what) {
  return Status::InvalidArgument("map.yaml: " + key + ": " + what);
}

Result<std::string> GetString(const YAML::Node& n, const std::string& key) {
  if (!n.IsScalar()) return Bad(key, "expected a string");
  return n.Scalar();
}

Result<double> GetDouble(const YAML::Node& n, const std::string& key) {
  if (!n.IsScalar()) return Bad(key, "expected a number");
  double v = 0;
  if (!YAML::convert<double>::decode(n, v) || !std::isfinite(v)) return Bad(key, "expected a finite number");
  return v;
}

Result<int64_t> GetInt(const YAML::Node& n, const std::string& key) {
  if (!n.IsScalar()) return Bad(key, "expected an integer");
  long long v = 0;
  if (!YAML::convert<long long>::decode(n, v)) return Bad(key, "expected an integer, got '" + n.Scalar() + "'");
  return static_cast<int64_t>(v);
}

Status ParseTileEntry(const YAML::Node& n, size_t i, MapTileEntry* e) {
  const std::string key = "tiles[" + std::to_string(i) + "]";
  if (!n.IsSequence() || n.size() != 4) return Bad(key, "expected [ix, iy, bytes, xxh3]");
  HDMAP_ASSIGN_OR_RETURN(int64_t ix, GetInt(n[0], key + ".ix"));
  HDMAP_ASSIGN_OR_RETURN(int64_t iy, GetInt(n[1], key + ".iy"));
  HDMAP_ASSIGN_OR_RETURN(int64_t bytes, GetInt(n[2], key + ".bytes"));
  HDMAP_ASSIGN_OR_RETURN(std::string hash, GetString(n[3], key + ".xxh3"));
  constexpr int64_t kMin = std::numeric_limits<int32_t>::min(), kMax = std::numeric_limits<int32_t>::max();
  if (ix < kMin || ix > kMax || iy < kMin || iy > kMax) return Bad(key, "tile key out of the int32 range");
  if (bytes <= 0) return Bad(key, "bytes must be > 0");
  if (!IsHex16(hash)) return Bad(key, "xxh3 must be 16 hex digits");
  e->key = {static_cast<int32_t>(ix), static_cast<int32_t>(iy)};
  e->bytes = static_cast<uint64_t>(bytes);
  e->xxh3 = internal::Lower(hash);
  return Status::Ok();
}

Status ParseMapYamlNode(const YAML::Node& root, MapDirInfo* info, std::vector<MapTileEntry>* tiles,
                        uint64_t max_tiles) {
  if (!root.IsMap()) return Status::InvalidArgument("map.yaml: not a YAML mapping");
  static const std::set<std::string> kKeys = {
      "format",          "format_version",      "map_id",     "frame",          "source", "tile_size",
      "ndt_resolutions", "evidence_resolution", "tile_codec", "projector_info", "tiles"};
  std::set<std::string> seen;
  for (const auto& kv : root) {
    if (!kv.first.IsScalar()) return Status::InvalidArgument("map.yaml: a key is not a string");
    const std::string k = kv.first.Scalar();
    if (!kKeys.count(k)) return Bad(k, "unknown key");
    if (!seen.insert(k).second) return Bad(k, "duplicate key");
  }
  for (const char* k :
       {"format", "format_version", "map_id", "tile_size", "ndt_resolutions", "evidence_resolution", "tiles"}) {
    if (!seen.count(k)) return Bad(k, "missing");
  }
  HDMAP_ASSIGN_OR_RETURN(std::string format, GetString(root["format"], "format"));
  if (format != kMapDirFormat)
    return Bad("format", "expected " + std::string(kMapDirFormat) + ", got '" + format + "'");
  HDMAP_ASSIGN_OR_RETURN(int64_t version, GetInt(root["format_version"], "format_version"));
  if (version < 1) return Bad("format_version", "must be >= 1");
  if (version > kMapDirFormatVersion) {
    return Status::Unimplemented("map.yaml: format_version " + std::to_string(version) +
                                 " is newer than this reader (" + std::to_string(kMapDirFormatVersion) + ")");
  }
  HDMAP_ASSIGN_OR_RETURN(info->map_id, GetString(root["map_id"], "map_id"));
  if (seen.count("frame")) {
    HDMAP_ASSIGN_OR_RETURN(info->frame, GetString(root["frame"], "frame"));
  }
  if (seen.count("source")) {
    HDMAP_ASSIGN_OR_RETURN(info->source, GetString(root["source"], "source"));
  }
  if (seen.count("tile_codec")) {
    HDMAP_ASSIGN_OR_RETURN(std::string codec, GetString(root["tile_codec"], "tile_codec"));
    if (codec != "exact") return Bad("tile_codec", "only 'exact' is defined, got '" + codec + "'");
  }
  if (seen.count("projector_info")) {
    HDMAP_ASSIGN_OR_RETURN(std::string p, GetString(root["projector_info"], "projector_info"));
    if (p != kProjectorInfoFileName) return Bad("projector_info", "must be " + std::string(kProjectorInfoFileName));
  }
  HDMAP_ASSIGN_OR_RETURN(info->tiles.tile_size, GetDouble(root["tile_size"], "tile_size"));
  const YAML::Node res = root["ndt_resolutions"];
  if (!res.IsSequence() || res.size() == 0 || res.size() > 16) {
    return Bad("ndt_resolutions", "expected a list of 1 to 16 numbers");
  }
  info->tiles.ndt_resolutions.clear();
  for (size_t i = 0; i < res.size(); ++i) {
    HDMAP_ASSIGN_OR_RETURN(double r, GetDouble(res[i], "ndt_resolutions[" + std::to_string(i) + "]"));
    info->tiles.ndt_resolutions.push_back(r);
  }
  HDMAP_ASSIGN_OR_RETURN(info->tiles.evidence_resolution,
                         GetDouble(root["evidence_resolution"], "evidence_resolution"));
  if (Status s = info->tiles.Validate(); !s.ok()) return Status::InvalidArgument("map.yaml: " + s.message());
  if (info->map_id.empty() || info->map_id.size() > kMaxMapIdBytes) return Bad("map_id", "must be 1 to 255 bytes");

  const YAML::Node list = root["tiles"];
  if (list.IsNull()) {
    tiles->clear();
    return Status::Ok();
  }
  if (!list.IsSequence()) return Bad("tiles", "expected a list");
  if (list.size() > max_tiles) return Bad("tiles", "more than " + std::to_string(max_tiles) + " tiles");
  tiles->assign(list.size(), MapTileEntry{});
  for (size_t i = 0; i < list.size(); ++i) HDMAP_RETURN_IF_ERROR(ParseTileEntry(list[i], i, &(*tiles)[i]));
  std::sort(tiles->begin(), tiles->end(), [](const auto& a, const auto& b) { return a.key < b.key; });
  for (size_t i = 1; i < tiles->size(); ++i) {
    if ((*tiles)[i].key == (*tiles)[i - 1].key) {
      return Bad("tiles", "tile " + TileFileName((*tiles)[i].key) + " listed twice");
    }
  }
  return Status::Ok();
}

Status CheckTileAgainst(const codec::DecodedTile& d, const MapDirInfo& info, core::TileKey key,
                        const std::string& path) {
  if (d.header.map_id != info.map_id) {
    return Status::DataLoss(path + ": tile belongs to map '" + d.header.map_id + "', map.yaml says '" + info.map_id +
                            "'");
  }
  if (d.header.key != key) return Status::DataLoss(path + ": the blob holds tile " + TileFileName(d.header.key));
  if (!SameConfig(d.tile.config(), info.tiles)) {
    return Status::DataLoss(path + ": tile layers (" + ConfigText(d.tile.config()) + ") differ from map.yaml (" +
                            ConfigText(info.tiles) + ")");
  }
  return Status::Ok();
}

Result<core::Tile> LoadTileFile(const std::string& path, const MapDirInfo& info, core::TileKey key,
                                const MapTileEntry* entry, const codec::DecodeOptions& decode) {
  if (!internal::IsRegularFile(path)) {
    return Status::NotFound(path + (entry ? ": listed in map.yaml but missing" : ": no such tile file"));
  }
  auto bytes = internal::ReadFileBounded(path, decode.max_bytes);
  if (!bytes.ok()) {
    if (bytes.status().code() == StatusCode::kInvalidArgument) return Status::DataLoss(bytes.status().message());
    return bytes.status();
  }
  if (entry) {
    if (bytes->size() != entry->bytes) {
      return Status::DataLoss(path + ": " + std::to_string(bytes->size()) + " bytes, map.yaml lists " +
                              std::to_string(entry->bytes));
    }
    if (codec::ContentHash(*bytes) != entry->xxh3) {
      return Status::DataLoss(path + ": content hash differs from map.yaml (file changed or damaged)");
    }
  }
  auto decoded = codec::DecodeTile(*bytes, decode);
  if (!decoded.ok()) return Status::DataLoss(path + ": " + decoded.status().message());
  if (decoded->header.profile != codec::Profile::kExact) {
    return Status::DataLoss(path + ": not an exact-profile tile (map directories hold the copy of record)");
  }
  HDMAP_RETURN_IF_ERROR(CheckTileAgainst(*decoded, info, key, path));
  return std::move(decoded->tile);
}

}  // namespace

std::string TileFileName(core::TileKey key) { return std::to_string(key.ix) + "_" + std::to_string(key.iy) + ".tile"; }

std::string MapYamlText(const MapDirInfo& info, const std::vector<MapTileEntry>& tiles) {
  std::string s = "# hdmap map directory: docs/formats.md, \"Map directories\"\n";
  s += "format: " + std::string(kMapDirFormat) + "\n";
  s += "format_version: " + std::to_string(kMapDirFormatVersion) + "\n";
  s += "map_id: " + YamlQuote(info.map_id) + "\n";
  s += "frame: " + YamlQuote(info.frame) + "\n";
  s += "source: " + YamlQuote(info.source) + "\n";
  s += "tile_size: " + FormatDouble(info.tiles.tile_size) + "\n";
  s += "ndt_resolutions: [";
  for (size_t i = 0; i < info.tiles.ndt_resolutions.size(); ++i) {
    s += (i ? ", " : "") + FormatDouble(info.tiles.ndt_resolutions[i]);
  }
  s += "]\n";
  s += "evidence_resolution: " + FormatDouble(info.tiles.evidence_resolution) + "\n";
  s += "tile_codec: exact\n";
  s += "projector_info: " + std::string(kProjectorInfoFileName) + "\n";
  s += "# [ix, iy, bytes, xxh3] per file tiles/<ix>_<iy>.tile\n";
  if (tiles.empty()) return s + "tiles: []\n";
  s += "tiles:\n";
  for (const auto& t : tiles) {
    s += "  - [" + std::to_string(t.key.ix) + ", " + std::to_string(t.key.iy) + ", " + std::to_string(t.bytes) +
         ", \"" + t.xxh3 + "\"]\n";
  }
  return s;
}

Status ParseMapYaml(const std::string& text, MapDirInfo* info, std::vector<MapTileEntry>* tiles, uint64_t max_tiles) {
  HDMAP_RETURN_IF_ERROR(internal::CheckYamlNesting(text, 16, "map.yaml"));
  try {
    const YAML::Node root = YAML::Load(text);
    return ParseMapYamlNode(root, info, tiles, max_tiles);
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(std::string("map.yaml: not valid YAML: ") + e.what());
  } catch (const std::exception& e) {
    return Status::InvalidArgument(std::string("map.yaml: ") + e.what());
  }
}

// --- MapDirWriter ------------------------------------------------------------------------------

Result<std::unique_ptr<MapDirWriter>> MapDirWriter::Create(const std::string& dir, const MapDirInfo& info,
                                                           const MapDirWriterOptions& options) {
  if (dir.empty()) return Status::InvalidArgument("map directory path is empty");
  HDMAP_RETURN_IF_ERROR(ValidateInfo(info));
  HDMAP_RETURN_IF_ERROR(internal::MakeDirectories(dir));
  const std::string yaml = JoinPath(dir, kMapYamlFileName);
  const std::string tiles_dir = JoinPath(dir, kMapTilesDirName);
  HDMAP_RETURN_IF_ERROR(internal::MakeDirectories(tiles_dir));
  HDMAP_ASSIGN_OR_RETURN(std::vector<std::string> existing, internal::ListFiles(tiles_dir, ".tile"));
  const bool has_yaml = fs::exists(yaml);
  if (!options.overwrite && (has_yaml || !existing.empty())) {
    return Status::AlreadyExists(
        dir + (has_yaml ? " already holds a map (map.yaml)" : " already holds tile files (an unfinished build?)"));
  }
  if (has_yaml && ::unlink(yaml.c_str()) != 0) {
    return Status::Unavailable("cannot remove " + yaml + ": " + std::strerror(errno));
  }
  for (const auto& name : existing) {
    const std::string p = JoinPath(tiles_dir, name);
    if (::unlink(p.c_str()) != 0) return Status::Unavailable("cannot remove " + p + ": " + std::strerror(errno));
  }
  return std::unique_ptr<MapDirWriter>(new MapDirWriter(dir, info, options));
}

MapDirWriter::~MapDirWriter() = default;

std::string MapDirWriter::TilePath(core::TileKey key) const {
  return JoinPath(JoinPath(dir_, kMapTilesDirName), TileFileName(key));
}

uint64_t MapDirWriter::tile_bytes() const {
  uint64_t n = 0;
  for (const auto& e : entries_) n += e.bytes;
  return n;
}

bool MapDirWriter::HasTile(core::TileKey key) const {
  auto it = std::lower_bound(entries_.begin(), entries_.end(), key,
                             [](const MapTileEntry& e, core::TileKey k) { return e.key < k; });
  return it != entries_.end() && it->key == key;
}

Status MapDirWriter::WriteTile(const core::Tile& tile) {
  if (finished_) return Status::FailedPrecondition("map directory already finished");
  if (!SameConfig(tile.config(), info_.tiles)) {
    return Status::InvalidArgument("tile " + TileFileName(tile.key()) + " has config (" + ConfigText(tile.config()) +
                                   "), the map has (" + ConfigText(info_.tiles) + ")");
  }
  codec::EncodeOptions eo;
  eo.profile = codec::Profile::kExact;
  eo.map_id = info_.map_id;
  HDMAP_ASSIGN_OR_RETURN(std::string bytes, codec::EncodeTile(tile, eo));
  const std::string path = TilePath(tile.key());
  HDMAP_RETURN_IF_ERROR(internal::WriteFileAtomic(path, bytes, options_.sync));
  ++writes_;
  MapTileEntry e{tile.key(), bytes.size(), codec::ContentHash(bytes)};
  auto it = std::lower_bound(entries_.begin(), entries_.end(), e.key,
                             [](const MapTileEntry& a, core::TileKey k) { return a.key < k; });
  if (it != entries_.end() && it->key == e.key) {
    *it = std::move(e);
  } else {
    entries_.insert(it, std::move(e));
  }
  return Status::Ok();
}

Result<core::Tile> MapDirWriter::ReadTile(core::TileKey key) const {
  auto it = std::lower_bound(entries_.begin(), entries_.end(), key,
                             [](const MapTileEntry& a, core::TileKey k) { return a.key < k; });
  if (it == entries_.end() || it->key != key) return Status::NotFound("tile " + TileFileName(key) + " was not written");
  codec::DecodeOptions d;
  d.max_bytes = std::max<uint64_t>(d.max_bytes, it->bytes);
  return LoadTileFile(TilePath(key), info_, key, &*it, d);
}

Status MapDirWriter::RemoveTile(core::TileKey key) {
  if (finished_) return Status::FailedPrecondition("map directory already finished");
  auto it = std::lower_bound(entries_.begin(), entries_.end(), key,
                             [](const MapTileEntry& a, core::TileKey k) { return a.key < k; });
  if (it == entries_.end() || it->key != key) return Status::Ok();
  const std::string path = TilePath(key);
  if (::unlink(path.c_str()) != 0 && errno != ENOENT) {
    return Status::Unavailable("cannot remove " + path + ": " + std::strerror(errno));
  }
  entries_.erase(it);
  return Status::Ok();
}

Status MapDirWriter::Finish() {
  if (finished_) return Status::FailedPrecondition("map directory already finished");
  if (options_.sync) HDMAP_RETURN_IF_ERROR(internal::SyncDirectory(JoinPath(dir_, kMapTilesDirName)));
  HDMAP_RETURN_IF_ERROR(WriteProjectorInfoFile(JoinPath(dir_, kProjectorInfoFileName), info_.projector));
  HDMAP_RETURN_IF_ERROR(
      internal::WriteFileAtomic(JoinPath(dir_, kMapYamlFileName), MapYamlText(info_, entries_), options_.sync));
  if (options_.sync) HDMAP_RETURN_IF_ERROR(internal::SyncDirectory(dir_));
  finished_ = true;
  return Status::Ok();
}

// --- MapDir ------------------------------------------------------------------------------------

Result<MapDir> MapDir::Open(const std::string& dir, const MapDirReadOptions& options) {
  if (!internal::IsDirectory(dir)) return Status::NotFound("no such map directory: " + dir);
  const std::string yaml = JoinPath(dir, kMapYamlFileName);
  if (!internal::IsRegularFile(yaml)) return Status::NotFound(dir + ": not a map directory (no map.yaml)");
  HDMAP_ASSIGN_OR_RETURN(std::string text, internal::ReadFileBounded(yaml, options.max_yaml_bytes));
  MapDir m;
  m.dir_ = dir;
  m.options_ = options;
  if (Status s = ParseMapYaml(text, &m.info_, &m.tiles_, options.max_tiles); !s.ok()) return s.WithContext(dir);
  const std::string proj = JoinPath(dir, kProjectorInfoFileName);
  if (!internal::IsRegularFile(proj)) return Status::NotFound(dir + ": " + kProjectorInfoFileName + " is missing");
  HDMAP_ASSIGN_OR_RETURN(m.info_.projector, ReadProjectorInfoFile(proj));
  return m;
}

bool MapDir::Contains(core::TileKey key) const {
  return std::binary_search(tiles_.begin(), tiles_.end(), MapTileEntry{key, 0, {}},
                            [](const MapTileEntry& a, const MapTileEntry& b) { return a.key < b.key; });
}

Result<core::Tile> MapDir::LoadTile(core::TileKey key) const {
  auto it = std::lower_bound(tiles_.begin(), tiles_.end(), key,
                             [](const MapTileEntry& a, core::TileKey k) { return a.key < k; });
  if (it == tiles_.end() || it->key != key) {
    return Status::NotFound(dir_ + ": tile " + TileFileName(key) + " is not in the map");
  }
  return LoadTileFile(JoinPath(JoinPath(dir_, kMapTilesDirName), TileFileName(key)), info_, key, &*it, options_.decode);
}

Result<std::vector<core::Tile>> MapDir::LoadTilesInBox(double min_x, double min_y, double max_x, double max_y) const {
  if (!std::isfinite(min_x) || !std::isfinite(min_y) || !std::isfinite(max_x) || !std::isfinite(max_y) ||
      min_x > max_x || min_y > max_y) {
    return Status::InvalidArgument("bad box");
  }
  const core::TileGrid grid(info_.tiles.tile_size);
  const core::TileKey lo = grid.KeyOf(min_x, min_y), hi = grid.KeyOf(max_x, max_y);
  std::vector<core::Tile> out;
  for (const auto& e : tiles_) {
    if (e.key.ix < lo.ix || e.key.ix > hi.ix || e.key.iy < lo.iy || e.key.iy > hi.iy) continue;
    HDMAP_ASSIGN_OR_RETURN(core::Tile t, LoadTile(e.key));
    out.push_back(std::move(t));
  }
  return out;
}

Result<std::vector<core::Tile>> MapDir::LoadAllTiles() const {
  std::vector<core::Tile> out;
  out.reserve(tiles_.size());
  for (const auto& e : tiles_) {
    HDMAP_ASSIGN_OR_RETURN(core::Tile t, LoadTile(e.key));
    out.push_back(std::move(t));
  }
  return out;
}

}  // namespace hdmap::tools
