#include "hdmap/client/local_tile_cache.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "hdmap/codec/tile_codec.hpp"

namespace hdmap::client {
namespace {

namespace fs = std::filesystem;
constexpr const char* kFormat = "hdmap-tile-cache-1";

// Writes `data` to `path` through a temp file, fsync and rename.
Status WriteAtomically(const std::string& path, const std::string& data) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return Status::Unavailable("cannot write " + tmp);
  const char* p = data.data();
  size_t left = data.size();
  bool ok = true;
  while (left > 0 && ok) {
    const ssize_t n = ::write(fd, p, left);
    if (n <= 0) {
      ok = false;
    } else {
      p += n;
      left -= static_cast<size_t>(n);
    }
  }
  ok = ok && ::fsync(fd) == 0;
  ok = (::close(fd) == 0) && ok;
  if (!ok || ::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    return Status::Unavailable("cannot write " + path);
  }
  const int dfd = ::open(fs::path(path).parent_path().c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return Status::Ok();
}

Result<std::string> ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound("cannot read " + path);
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

Result<LocalTileCache> LocalTileCache::Open(const std::string& dir, const std::string& map_id, bool exact) {
  if (map_id.empty() || map_id.find('/') != std::string::npos || map_id[0] == '.') {
    return Status::InvalidArgument("tile cache: bad map id '" + map_id + "'");
  }
  LocalTileCache c;
  c.root_ = (fs::path(dir) / map_id).string();
  c.map_id_ = map_id;
  c.exact_ = exact;
  std::error_code ec;
  fs::create_directories(fs::path(c.root_) / "tiles", ec);
  if (ec) return Status::Unavailable("tile cache: cannot create " + c.root_ + ": " + ec.message());
  const std::string manifest = c.root_ + "/manifest.json";
  if (!fs::exists(manifest)) return c;
  HDMAP_ASSIGN_OR_RETURN(std::string text, ReadAll(manifest));
  try {
    const auto j = nlohmann::json::parse(text);
    if (j.at("format").get<std::string>() != kFormat) return Status::DataLoss(manifest + ": unknown format");
    if (j.at("map_id").get<std::string>() != map_id) return Status::DataLoss(manifest + ": belongs to another map");
    const bool cached_exact = j.at("profile").get<std::string>() == "exact";
    if (cached_exact != exact) {
      return Status::InvalidArgument(manifest + ": this cache holds the " + (cached_exact ? "exact" : "compact") +
                                     " profile");
    }
    c.map_version_ = j.at("map_version").get<uint64_t>();
    for (const auto& t : j.at("tiles")) {
      CachedTile ct;
      ct.version = t.at("version").get<uint64_t>();
      ct.map_version = t.at("map_version").get<uint64_t>();
      ct.hash = t.at("hash").get<std::string>();
      ct.bytes = t.at("bytes").get<uint64_t>();
      ct.file = t.at("file").get<std::string>();
      if (ct.file.find('/') != std::string::npos) return Status::DataLoss(manifest + ": bad file name");
      c.tiles_[core::TileKey{t.at("ix").get<int32_t>(), t.at("iy").get<int32_t>()}] = ct;
    }
  } catch (const nlohmann::json::exception& e) {
    return Status::DataLoss(manifest + ": " + e.what());
  }
  return c;
}

std::vector<hdmap::v1::HeldTile> LocalTileCache::Held() const {
  std::vector<hdmap::v1::HeldTile> out;
  out.reserve(tiles_.size());
  for (const auto& [k, t] : tiles_) {
    hdmap::v1::HeldTile h;
    h.mutable_key()->set_ix(k.ix);
    h.mutable_key()->set_iy(k.iy);
    h.set_version(t.version);
    out.push_back(h);
  }
  return out;
}

std::string LocalTileCache::TilePath(core::TileKey key) const {
  const auto it = tiles_.find(key);
  if (it == tiles_.end()) return {};
  return root_ + "/tiles/" + it->second.file;
}

Status LocalTileCache::Stage(const hdmap::v1::TileUpdate& u) {
  const core::TileKey key{u.info().key().ix(), u.info().key().iy()};
  const auto it = tiles_.find(key);
  if (u.info().deleted()) {
    if (it != tiles_.end()) {
      obsolete_.push_back(it->second.file);
      tiles_.erase(it);
    }
    return Status::Ok();
  }
  const std::string hash = codec::ContentHash(u.blob());
  if (hash != u.content_hash()) {
    return Status::DataLoss("tile (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) +
                            "): content hash mismatch (received " + hash + ", announced " + u.content_hash() + ")");
  }
  auto header = codec::ReadHeader(u.blob());
  if (!header.ok())
    return header.status().WithContext("tile (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) + ")");
  if (header->key != key) return Status::DataLoss("tile blob holds another key than announced");
  CachedTile ct;
  ct.version = u.info().version();
  ct.map_version = u.info().map_version();
  ct.hash = hash;
  ct.bytes = u.blob().size();
  ct.file = std::to_string(key.ix) + "_" + std::to_string(key.iy) + "_v" + std::to_string(ct.version) + ".tile";
  HDMAP_RETURN_IF_ERROR(WriteAtomically(root_ + "/tiles/" + ct.file, u.blob()));
  if (it != tiles_.end()) {
    if (it->second.file != ct.file) obsolete_.push_back(it->second.file);
    it->second = ct;
  } else {
    tiles_.emplace(key, ct);
  }
  return Status::Ok();
}

Status LocalTileCache::Save(uint64_t map_version) {
  nlohmann::json j;
  j["format"] = kFormat;
  j["map_id"] = map_id_;
  j["profile"] = exact_ ? "exact" : "compact";
  j["map_version"] = map_version;
  j["tiles"] = nlohmann::json::array();
  std::set<std::string> live;
  for (const auto& [k, t] : tiles_) {
    j["tiles"].push_back({{"ix", k.ix},
                          {"iy", k.iy},
                          {"version", t.version},
                          {"map_version", t.map_version},
                          {"hash", t.hash},
                          {"bytes", t.bytes},
                          {"file", t.file}});
    live.insert(t.file);
  }
  HDMAP_RETURN_IF_ERROR(WriteAtomically(root_ + "/manifest.json", j.dump(1)));
  map_version_ = map_version;
  for (const auto& f : obsolete_) {
    if (!live.count(f)) std::remove((root_ + "/tiles/" + f).c_str());
  }
  obsolete_.clear();
  return Status::Ok();
}

Result<std::string> LocalTileCache::ReadBlob(core::TileKey key) const {
  const auto it = tiles_.find(key);
  if (it == tiles_.end()) {
    return Status::NotFound("tile (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) + ") is not cached");
  }
  HDMAP_ASSIGN_OR_RETURN(std::string blob, ReadAll(root_ + "/tiles/" + it->second.file));
  if (codec::ContentHash(blob) != it->second.hash) {
    return Status::DataLoss("cached tile " + it->second.file + " does not match its hash");
  }
  return blob;
}

Result<SyncStats> SyncTiles(MapClient& client, LocalTileCache& cache, const hdmap::v1::Region& region) {
  hdmap::v1::FetchUpdatedTilesRequest req;
  req.set_map_id(cache.map_id());
  *req.mutable_region() = region;
  req.set_profile(cache.exact() ? hdmap::v1::TILE_PROFILE_EXACT : hdmap::v1::TILE_PROFILE_COMPACT);
  const auto held = cache.Held();
  if (held.empty()) {
    req.set_since_map_version(0);
  } else {
    for (const auto& h : held) *req.add_held() = h;
  }
  SyncStats stats;
  HDMAP_ASSIGN_OR_RETURN(uint64_t watermark, client.FetchUpdatedTiles(req, [&](hdmap::v1::TileUpdate& u) -> Status {
    HDMAP_RETURN_IF_ERROR(cache.Stage(u));
    if (u.info().deleted()) {
      ++stats.deleted;
    } else {
      ++stats.fetched;
      stats.bytes += u.blob().size();
    }
    return Status::Ok();
  }));
  HDMAP_RETURN_IF_ERROR(cache.Save(std::max(watermark, cache.map_version())));
  stats.map_version = cache.map_version();
  stats.cached = static_cast<uint32_t>(cache.tiles().size());
  return stats;
}

}  // namespace hdmap::client
