// hdmapctl map push: a map directory (map build / import autoware) → a map on hdmapd
// (CreateMap from its map.yaml, then ImportBaseMap of every tile, one atomic commit).
#include <iostream>
#include <memory>

#include "cli_common.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "map_push_cmd.hpp"
#include "service_common.hpp"

namespace hdmap::cli {
namespace {

struct PushFlags {
  std::string dir;
  std::string map_id;
  std::string import_id;
  std::string review_policy = "auto";
  uint32_t k = 1;
  bool replace = false;
};

hdmap::v1::Projection ToProto(const core::ProjectorInfo& p) {
  hdmap::v1::Projection out;
  switch (p.projector_type) {
    case core::ProjectorType::kLocal: out.set_projector_type(hdmap::v1::PROJECTOR_LOCAL); break;
    case core::ProjectorType::kLocalCartesian: out.set_projector_type(hdmap::v1::PROJECTOR_LOCAL_CARTESIAN); break;
    case core::ProjectorType::kLocalCartesianUtm:
      out.set_projector_type(hdmap::v1::PROJECTOR_LOCAL_CARTESIAN_UTM);
      break;
    case core::ProjectorType::kMgrs: out.set_projector_type(hdmap::v1::PROJECTOR_MGRS); break;
    case core::ProjectorType::kTransverseMercator:
      out.set_projector_type(hdmap::v1::PROJECTOR_TRANSVERSE_MERCATOR);
      break;
  }
  out.set_vertical_datum(p.vertical_datum == core::VerticalDatum::kEgm2008 ? hdmap::v1::VERTICAL_DATUM_EGM2008
                                                                           : hdmap::v1::VERTICAL_DATUM_WGS84);
  out.set_origin_latitude_deg(p.map_origin.latitude_deg);
  out.set_origin_longitude_deg(p.map_origin.longitude_deg);
  out.set_origin_altitude_m(p.map_origin.altitude_m);
  out.set_mgrs_grid(p.mgrs_grid);
  if (p.projector_type == core::ProjectorType::kTransverseMercator) out.set_scale_factor(p.scale_factor);
  return out;
}

int RunPush(const PushFlags& f, const GlobalOptions& g) {
  if (f.review_policy != "auto" && f.review_policy != "review") {
    return Fail(Status::InvalidArgument("--review-policy: 'auto' or 'review', not '" + f.review_policy + "'"));
  }
  if (f.k < 1) return Fail(Status::InvalidArgument("--confirmations: at least 1"));
  auto dir = tools::MapDir::Open(f.dir);
  if (!dir.ok()) return Fail(dir.status());
  const tools::MapDirInfo& info = dir->info();
  const std::string map_id = f.map_id.empty() ? info.map_id : f.map_id;
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());

  hdmap::v1::CreateMapRequest req;
  req.set_map_id(map_id);
  *req.mutable_projection() = ToProto(info.projector);
  req.mutable_tile_layout()->set_tile_size_m(info.tiles.tile_size);
  for (double r : info.tiles.ndt_resolutions) req.mutable_tile_layout()->add_ndt_resolutions_m(r);
  req.mutable_tile_layout()->set_evidence_resolution_m(info.tiles.evidence_resolution);
  req.mutable_settings()->set_review_policy(f.review_policy == "auto" ? hdmap::v1::REVIEW_POLICY_AUTO_MERGE
                                                                      : hdmap::v1::REVIEW_POLICY_REVIEW);
  req.mutable_settings()->set_confirmations_k(f.k);
  bool created = true;
  auto m = (*client)->CreateMap(req);
  if (!m.ok()) {
    if (m.status().code() != StatusCode::kAlreadyExists) return Fail(m.status());
    created = false;  // pushing into an existing map (same id): the import checks the layout
  }
  // Tiles re-encoded with the target map id (exact profile: the copy of record).
  std::vector<std::string> blobs;
  blobs.reserve(dir->tiles().size());
  for (const auto& e : dir->tiles()) {
    auto t = dir->LoadTile(e.key);
    if (!t.ok()) return Fail(t.status());
    codec::EncodeOptions eo;
    eo.map_id = map_id;
    auto blob = codec::EncodeTile(*t, eo);
    if (!blob.ok()) return Fail(blob.status());
    blobs.push_back(std::move(*blob));
  }
  const std::string import_id = f.import_id.empty() ? info.map_id + "-base" : f.import_id;
  auto r = (*client)->ImportBaseMap(map_id, import_id, f.replace, blobs);
  if (!r.ok()) return Fail(r.status());
  if (g.json) {
    PrintJson({{"map_id", map_id},
               {"created", created},
               {"import_id", import_id},
               {"job_id", r->job_id()},
               {"map_version", r->map_version()},
               {"tiles_written", r->tiles_written()},
               {"tiles_deleted", r->tiles_deleted()},
               {"already_applied", r->already_applied()}});
  } else {
    std::cout << (created ? "created map " : "map ") << map_id << "\n";
    if (r->already_applied()) {
      std::cout << "import " << import_id << " was applied before: nothing changed (map version "
                << r->map_version() << ")\n";
    } else {
      std::cout << "imported " << r->tiles_written() << " tiles (" << r->tiles_deleted() << " deleted) as "
                << r->job_id() << ", map version " << r->map_version() << "\n";
    }
  }
  return kExitOk;
}

}  // namespace

void AddMapPushCommand(CLI::App* map, GlobalOptions& g, int* exit_code) {
  auto f = std::make_shared<PushFlags>();
  auto* pc = map->add_subcommand("push", "create the map on hdmapd (if new) and import a map directory's tiles");
  pc->add_option("dir", f->dir, "map directory (hdmapctl map build / import autoware)")->required();
  pc->add_option("--map-id", f->map_id, "map id on the server (default: the directory's)");
  pc->add_option("--import-id", f->import_id, "idempotency key (default: <map id>-base)");
  pc->add_option("--review-policy", f->review_policy, "new map: auto (apply confirmed changes) or review")
      ->capture_default_str();
  pc->add_option("--confirmations", f->k, "new map: logs that confirm a change region (K)")->capture_default_str();
  pc->add_flag("--replace", f->replace, "delete the map's tiles that the directory does not have");
  pc->callback([f, &g, exit_code] { *exit_code = RunPush(*f, g); });
}

}  // namespace hdmap::cli
