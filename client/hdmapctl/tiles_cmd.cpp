// hdmapctl tiles list|fetch: the versioned tiles of a map; `fetch` keeps a local cache
// (client/local_tile_cache.hpp) and transfers only tiles newer than the cached versions.
#include <iomanip>
#include <iostream>

#include "hdmap/client/local_tile_cache.hpp"
#include "service_common.hpp"
#include "tile_file_cmd.hpp"

namespace hdmap::cli {
namespace {

struct TileFlags {
  std::string map, bbox, latlon, cache;
  uint64_t at_version = 0;
  uint32_t limit = 0;
  bool deleted = false, exact = false;
};

int RunList(const TileFlags& f, const GlobalOptions& g) {
  auto region = ParseRegion(f.bbox, f.latlon);
  if (!region.ok()) return Fail(region.status());
  hdmap::v1::ListTilesRequest req;
  req.set_map_id(f.map);
  *req.mutable_region() = *region;
  req.set_at_map_version(f.at_version);
  req.set_include_deleted(f.deleted);
  req.set_limit(f.limit);
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto r = (*client)->ListTiles(req);
  if (!r.ok()) return Fail(r.status());
  if (g.json) {
    nlohmann::json j = ProtoToJson(*r);
    PrintJson(j);
    return kExitOk;
  }
  std::cout << r->tiles_size() << " tiles at map version " << r->map_version() << (r->truncated() ? " (truncated)" : "")
            << "\n";
  for (const auto& t : r->tiles()) {
    std::cout << std::setw(6) << t.key().ix() << std::setw(6) << t.key().iy() << "  v" << std::left << std::setw(5)
              << t.version() << std::right << " map v" << std::left << std::setw(5) << t.map_version() << std::right
              << (t.deleted() ? " deleted" : "") << " " << t.compact_bytes() << " B compact, " << t.exact_bytes()
              << " B exact, job " << t.job_id() << "\n";
  }
  return kExitOk;
}

int RunFetch(const TileFlags& f, const GlobalOptions& g) {
  if (f.cache.empty()) return UsageError("tiles fetch: --cache DIR is required");
  auto region = ParseRegion(f.bbox, f.latlon);
  if (!region.ok()) return Fail(region.status());
  auto cache = client::LocalTileCache::Open(f.cache, f.map, f.exact);
  if (!cache.ok()) return Fail(cache.status());
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  const uint64_t before = cache->map_version();
  auto s = client::SyncTiles(**client, *cache, *region);
  if (!s.ok()) return Fail(s.status());
  if (g.json) {
    PrintJson({{"map_id", f.map},
               {"cache", f.cache},
               {"fetched", s->fetched},
               {"deleted", s->deleted},
               {"bytes", s->bytes},
               {"cached", s->cached},
               {"map_version_before", before},
               {"map_version", s->map_version}});
  } else {
    std::cout << "fetched " << s->fetched << " tiles (" << s->bytes << " bytes), deleted " << s->deleted
              << "; the cache holds " << s->cached << " tiles at map version " << s->map_version << "\n";
  }
  return kExitOk;
}

}  // namespace

void AddTilesCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto* tiles = app.add_subcommand("tiles", "versioned map tiles");
  tiles->require_subcommand(1);
  auto f = std::make_shared<TileFlags>();
  auto region_flags = [f](CLI::App* c) {
    c->add_option("--map", f->map, "map id")->required();
    c->add_option("--bbox", f->bbox, "min_x,min_y,max_x,max_y in the map frame (m)");
    c->add_option("--latlon", f->latlon, "min_lat,min_lon,max_lat,max_lon (deg, WGS84)");
  };
  auto* list = tiles->add_subcommand("list", "list the latest (or as-of) tile versions");
  region_flags(list);
  list->add_option("--at-version", f->at_version, "state as of this map version (default: latest)");
  list->add_option("--limit", f->limit, "at most this many tiles, paged through (default 0 = all)");
  list->add_flag("--deleted", f->deleted, "include deletion markers");
  list->callback([f, &g, exit_code] { *exit_code = RunList(*f, g); });
  auto* fetch = tiles->add_subcommand("fetch", "update a local tile cache: only newer tiles are transferred");
  region_flags(fetch);
  fetch->add_option("--cache", f->cache, "cache directory (tiles under DIR/<map>)")->required();
  fetch->add_flag("--exact", f->exact, "cache the exact profile instead of compact");
  fetch->callback([f, &g, exit_code] { *exit_code = RunFetch(*f, g); });
  AddTileFileCommands(tiles, g, exit_code);  // inspect, export: local tile files
}

}  // namespace hdmap::cli
