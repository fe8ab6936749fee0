// hdmapctl changes list|show|accept|reject|export|render: change regions of a map's reports.
//   export --geojson OUT: the regions as WGS84 polygons (their x/y boxes, corners through the map's
//                         projection), one Feature each, for QGIS.
//   render ID --png OUT:  a top-down view of the map around a report (or one region): the coarse
//                         NDT cells of the current tiles in grey, cells inside change regions
//                         coloured by type (added green, removed red, changed orange), the region
//                         boxes outlined, and a legend.
#include <cairo.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <iostream>

#include "changes_score_cmd.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "service_common.hpp"

namespace hdmap::cli {
namespace {

namespace v1 = hdmap::v1;

std::string Lower(std::string s, const std::string& prefix) {
  if (s.rfind(prefix, 0) == 0) s = s.substr(prefix.size());
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

struct Filters {
  std::string map, bbox, latlon, type, state, review;
  int64_t since_ns = 0, until_ns = 0;
  double min_confidence = 0.0;
  uint32_t limit = 100;
};

Result<v1::ListChangeReportsRequest> Request(const Filters& f) {
  v1::ListChangeReportsRequest r;
  r.set_map_id(f.map);
  HDMAP_ASSIGN_OR_RETURN(*r.mutable_region(), ParseRegion(f.bbox, f.latlon));
  r.set_since_ns(f.since_ns);
  r.set_until_ns(f.until_ns);
  HDMAP_ASSIGN_OR_RETURN(int t, ParseEnumFlag(f.type, "--type", v1::ChangeType_descriptor(), "CHANGE_"));
  HDMAP_ASSIGN_OR_RETURN(int s, ParseEnumFlag(f.state, "--state", v1::RegionState_descriptor(), "REGION_"));
  HDMAP_ASSIGN_OR_RETURN(int v, ParseEnumFlag(f.review, "--review", v1::ReviewState_descriptor(), "REVIEW_"));
  r.set_type(static_cast<v1::ChangeType>(t));
  r.set_state(static_cast<v1::RegionState>(s));
  r.set_review(static_cast<v1::ReviewState>(v));
  r.set_min_confidence(f.min_confidence);
  r.set_limit(f.limit);
  return r;
}

void PrintRegion(const v1::ChangeRegion& r) {
  std::cout << std::left << std::setw(20) << r.region_id() << " " << std::setw(8)
            << Lower(v1::ChangeType_Name(r.type()), "CHANGE_") << " " << std::setw(10)
            << Lower(v1::RegionState_Name(r.state()), "REGION_") << " " << std::setw(9)
            << Lower(v1::ReviewState_Name(r.review()), "REVIEW_") << std::right << std::fixed << std::setprecision(2)
            << " conf " << r.confidence() << " vol " << r.volume_m3() << " m3 box [" << r.bbox_min().x() << ", "
            << r.bbox_min().y() << "]-[" << r.bbox_max().x() << ", " << r.bbox_max().y() << "] logs "
            << r.supporting_logs() << std::defaultfloat << "\n";
}

// The map's projection as core::ProjectorInfo (the inverse of the server's conversion).
Result<core::MapProjector> Projector(const v1::MapInfo& m) {
  core::ProjectorInfo info;
  const auto& p = m.projection();
  switch (p.projector_type()) {
    case v1::PROJECTOR_LOCAL_CARTESIAN:
      info.projector_type = core::ProjectorType::kLocalCartesian;
      break;
    case v1::PROJECTOR_LOCAL_CARTESIAN_UTM:
      info.projector_type = core::ProjectorType::kLocalCartesianUtm;
      break;
    case v1::PROJECTOR_MGRS:
      info.projector_type = core::ProjectorType::kMgrs;
      break;
    case v1::PROJECTOR_TRANSVERSE_MERCATOR:
      info.projector_type = core::ProjectorType::kTransverseMercator;
      break;
    default:
      return Status::FailedPrecondition("map '" + m.map_id() + "' is not geo-referenced: no WGS84 export possible");
  }
  info.vertical_datum =
      p.vertical_datum() == v1::VERTICAL_DATUM_EGM2008 ? core::VerticalDatum::kEgm2008 : core::VerticalDatum::kWgs84;
  info.map_origin = {p.origin_latitude_deg(), p.origin_longitude_deg(), p.origin_altitude_m()};
  info.mgrs_grid = p.mgrs_grid();
  if (p.scale_factor() != 0) info.scale_factor = p.scale_factor();
  if (info.vertical_datum == core::VerticalDatum::kEgm2008) {
    info.vertical_datum = core::VerticalDatum::kWgs84;  // heights are not exported: x/y only
  }
  return core::MapProjector::Create(info);
}

int RunList(const Filters& f, const GlobalOptions& g) {
  auto req = Request(f);
  if (!req.ok()) return Fail(req.status());
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto regions = (*client)->ListChangeReports(*req);
  if (!regions.ok()) return Fail(regions.status());
  if (g.json) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& r : *regions) a.push_back(ProtoToJson(r));
    PrintJson({{"regions", a}});
  } else {
    if (regions->empty()) std::cout << "no change regions\n";
    for (const auto& r : *regions) PrintRegion(r);
  }
  return kExitOk;
}

int RunShow(const std::string& map, const std::string& id, bool report, const GlobalOptions& g) {
  v1::GetChangeReportRequest req;
  if (report) {
    req.set_report_id(id);
  } else {
    if (map.empty()) return UsageError("changes show: --map is required for a region id (or use --report)");
    req.set_map_id(map);
    req.set_region_id(id);
  }
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto r = (*client)->GetChangeReport(req);
  if (!r.ok()) return Fail(r.status());
  if (g.json) {
    if (report) {
      PrintJson({{"report", ProtoToJson(r->report())}});
    } else {
      PrintJson({{"region", ProtoToJson(r->region())}});
    }
    return kExitOk;
  }
  if (report) {
    std::cout << "report " << r->report().report_id() << " of job " << r->report().job_id() << ", "
              << r->report().regions_size() << " regions\n";
    for (const auto& g2 : r->report().regions()) PrintRegion(g2);
    if (!r->report().summary_json().empty()) std::cout << "summary " << r->report().summary_json() << "\n";
  } else {
    PrintRegion(r->region());
    if (!r->region().reviewer().empty()) {
      std::cout << "reviewed by " << r->region().reviewer() << ": " << r->region().review_comment() << "\n";
    }
  }
  return kExitOk;
}

int RunReview(const std::string& map, const std::string& id, const std::string& comment, bool accept,
              const GlobalOptions& g) {
  v1::ReviewChangeRequest req;
  req.set_map_id(map);
  req.set_region_id(id);
  req.set_decision(accept ? v1::REVIEW_ACCEPT : v1::REVIEW_REJECT);
  req.set_comment(comment);
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto r = (*client)->ReviewChange(req);
  if (!r.ok()) return Fail(r.status());
  if (g.json) {
    PrintJson({{"region", ProtoToJson(r->region())}, {"apply_pending", r->apply_pending()}});
  } else {
    PrintRegion(r->region());
    if (r->apply_pending()) std::cout << "accepted: the workers apply it to the published map\n";
  }
  return kExitOk;
}

int RunExport(const Filters& f, const std::string& out, const GlobalOptions& g) {
  if (out.empty()) return UsageError("changes export: --geojson OUT is required");
  auto req = Request(f);
  if (!req.ok()) return Fail(req.status());
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto map = (*client)->GetMapInfo(f.map);
  if (!map.ok()) return Fail(map.status());
  auto proj = Projector(*map);
  if (!proj.ok()) return Fail(proj.status());
  auto regions = (*client)->ListChangeReports(*req);
  if (!regions.ok()) return Fail(regions.status());
  nlohmann::json features = nlohmann::json::array();
  for (const auto& r : *regions) {
    const double xs[4] = {r.bbox_min().x(), r.bbox_max().x(), r.bbox_max().x(), r.bbox_min().x()};
    const double ys[4] = {r.bbox_min().y(), r.bbox_min().y(), r.bbox_max().y(), r.bbox_max().y()};
    nlohmann::json ring = nlohmann::json::array();
    for (int i = 0; i <= 4; ++i) {
      auto ll = proj->Reverse(core::Vec3(xs[i % 4], ys[i % 4], 0.0));
      if (!ll.ok()) return Fail(ll.status().WithContext("region " + r.region_id()));
      ring.push_back({ll->lon_deg, ll->lat_deg});  // GeoJSON: [lon, lat]
    }
    features.push_back({{"type", "Feature"},
                        {"geometry", {{"type", "Polygon"}, {"coordinates", nlohmann::json::array({ring})}}},
                        {"properties",
                         {{"region_id", r.region_id()},
                          {"type", Lower(v1::ChangeType_Name(r.type()), "CHANGE_")},
                          {"state", Lower(v1::RegionState_Name(r.state()), "REGION_")},
                          {"review", Lower(v1::ReviewState_Name(r.review()), "REVIEW_")},
                          {"confidence", r.confidence()},
                          {"volume_m3", r.volume_m3()},
                          {"supporting_logs", r.supporting_logs()},
                          {"min_z_m", r.bbox_min().z()},
                          {"max_z_m", r.bbox_max().z()},
                          {"first_seen_ns", r.first_seen_ns()},
                          {"last_seen_ns", r.last_seen_ns()}}}});
  }
  const nlohmann::json fc = {{"type", "FeatureCollection"}, {"name", "hdmap changes " + f.map}, {"features", features}};
  std::ofstream o(out, std::ios::trunc);
  o << fc.dump(1) << "\n";
  if (!o) return Fail(Status::Unavailable("cannot write " + out));
  if (g.json) {
    PrintJson({{"geojson", out}, {"features", features.size()}});
  } else {
    std::cout << "wrote " << features.size() << " regions to " << out << "\n";
  }
  return kExitOk;
}

// ----------------------------------------------------------------------------------- render

struct Rgb {
  double r, g, b;
};
Rgb TypeColour(v1::ChangeType t) {
  switch (t) {
    case v1::CHANGE_ADDED:
      return {0.10, 0.70, 0.20};
    case v1::CHANGE_REMOVED:
      return {0.85, 0.15, 0.15};
    default:
      return {0.95, 0.55, 0.05};
  }
}

int RunRender(const std::string& map, const std::string& id, const std::string& png, int max_px,
              const GlobalOptions& g) {
  if (png.empty()) return UsageError("changes render: --png OUT.png is required");
  if (map.empty()) return UsageError("changes render: --map is required");
  if (max_px < 64 || max_px > 8192) return UsageError("--size must be in [64, 8192] px");
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  // ID: a report id, else a region id of --map.
  std::vector<v1::ChangeRegion> regions;
  v1::GetChangeReportRequest rq;
  rq.set_report_id(id);
  auto rep = (*client)->GetChangeReport(rq);
  if (rep.ok()) {
    regions.assign(rep->report().regions().begin(), rep->report().regions().end());
  } else if (rep.status().code() == StatusCode::kNotFound || rep.status().code() == StatusCode::kInvalidArgument) {
    v1::GetChangeReportRequest rg;
    rg.set_map_id(map);
    rg.set_region_id(id);
    auto reg = (*client)->GetChangeReport(rg);
    if (!reg.ok()) return Fail(reg.status().WithContext("'" + id + "' is neither a report nor a region"));
    regions.push_back(reg->region());
  } else {
    return Fail(rep.status());
  }
  if (regions.empty()) return Fail(Status::NotFound("report " + id + " has no regions"));
  double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
  for (const auto& r : regions) {
    x0 = std::min(x0, r.bbox_min().x());
    y0 = std::min(y0, r.bbox_min().y());
    x1 = std::max(x1, r.bbox_max().x());
    y1 = std::max(y1, r.bbox_max().y());
  }
  const double margin = std::max(20.0, 0.25 * std::max(x1 - x0, y1 - y0));
  x0 -= margin;
  y0 -= margin;
  x1 += margin;
  y1 += margin;
  // The current tiles of the view (compact profile), their coarse layer's cells.
  v1::ListTilesRequest lt;
  lt.set_map_id(map);
  auto* b = lt.mutable_region()->mutable_map_box();
  b->set_min_x(x0);
  b->set_min_y(y0);
  b->set_max_x(x1);
  b->set_max_y(y1);
  auto tiles = (*client)->ListTiles(lt);
  if (!tiles.ok()) return Fail(tiles.status());
  struct Cell {
    double x, y, size;
    uint64_t count;
  };
  std::vector<Cell> cells;
  uint64_t max_count = 1;
  for (const auto& t : tiles->tiles()) {
    v1::GetTileRequest gt;
    gt.set_map_id(map);
    *gt.mutable_key() = t.key();
    gt.set_version(t.version());
    auto tile = (*client)->GetTile(gt);
    if (!tile.ok()) return Fail(tile.status());
    auto decoded = codec::DecodeTile(tile->blob());
    if (!decoded.ok()) return Fail(decoded.status().WithContext("tile"));
    if (decoded->tile.num_layers() == 0) continue;
    const double res = decoded->tile.config().ndt_resolutions[0];
    for (const auto& kc : decoded->tile.SortedCells(0)) {
      const uint64_t n = static_cast<uint64_t>(kc.stats.count);
      cells.push_back({kc.key.x() * res, kc.key.y() * res, res, n});
      max_count = std::max(max_count, n);
    }
  }
  const double w_m = x1 - x0, h_m = y1 - y0;
  const double scale = max_px / std::max(w_m, h_m);  // px per metre
  const int legend_h = 28;
  const int W = std::max(64, static_cast<int>(std::ceil(w_m * scale))),
            H = std::max(64, static_cast<int>(std::ceil(h_m * scale))) + legend_h;
  cairo_surface_t* surf = cairo_image_surface_create(CAIRO_FORMAT_RGB24, W, H);
  cairo_t* cr = cairo_create(surf);
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_paint(cr);
  auto px = [&](double x) { return (x - x0) * scale; };
  auto py = [&](double y) { return (y1 - y) * scale; };  // north up
  auto inside = [&](const Cell& c, const v1::ChangeRegion& r) {
    return c.x + c.size > r.bbox_min().x() && c.x < r.bbox_max().x() && c.y + c.size > r.bbox_min().y() &&
           c.y < r.bbox_max().y();
  };
  for (const auto& c : cells) {
    const v1::ChangeRegion* hit = nullptr;
    for (const auto& r : regions) {
      if (inside(c, r)) hit = &r;
    }
    if (hit) {
      const Rgb col = TypeColour(hit->type());
      cairo_set_source_rgb(cr, col.r, col.g, col.b);
    } else {
      const double v = 0.85 - 0.6 * std::log1p(double(c.count)) / std::log1p(double(max_count));
      cairo_set_source_rgb(cr, v, v, v);
    }
    cairo_rectangle(cr, px(c.x), py(c.y + c.size), c.size * scale, c.size * scale);
    cairo_fill(cr);
  }
  cairo_set_line_width(cr, 2.0);
  for (const auto& r : regions) {
    const Rgb col = TypeColour(r.type());
    cairo_set_source_rgb(cr, col.r * 0.6, col.g * 0.6, col.b * 0.6);
    cairo_rectangle(cr, px(r.bbox_min().x()), py(r.bbox_max().y()), (r.bbox_max().x() - r.bbox_min().x()) * scale,
                    (r.bbox_max().y() - r.bbox_min().y()) * scale);
    cairo_stroke(cr);
  }
  // Legend strip.
  cairo_set_source_rgb(cr, 0.97, 0.97, 0.97);
  cairo_rectangle(cr, 0, H - legend_h, W, legend_h);
  cairo_fill(cr);
  cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, 12);
  double lx = 8;
  for (auto t : {v1::CHANGE_ADDED, v1::CHANGE_REMOVED, v1::CHANGE_CHANGED}) {
    const Rgb col = TypeColour(t);
    cairo_set_source_rgb(cr, col.r, col.g, col.b);
    cairo_rectangle(cr, lx, H - legend_h + 8, 12, 12);
    cairo_fill(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, lx + 16, H - legend_h + 19);
    const std::string name = Lower(v1::ChangeType_Name(t), "CHANGE_");
    cairo_show_text(cr, name.c_str());
    lx += 90;
  }
  char scale_text[64];
  std::snprintf(scale_text, sizeof(scale_text), "%s  %.0f x %.0f m", map.c_str(), w_m, h_m);
  cairo_move_to(cr, lx, H - legend_h + 19);
  cairo_show_text(cr, scale_text);
  cairo_surface_flush(surf);
  const cairo_status_t st = cairo_surface_write_to_png(surf, png.c_str());
  cairo_destroy(cr);
  cairo_surface_destroy(surf);
  if (st != CAIRO_STATUS_SUCCESS)
    return Fail(Status::Unavailable("cannot write " + png + ": " + cairo_status_to_string(st)));
  if (g.json) {
    PrintJson({{"png", png},
               {"width", W},
               {"height", H},
               {"regions", regions.size()},
               {"cells", cells.size()},
               {"tiles", tiles->tiles_size()}});
  } else {
    std::cout << "wrote " << png << " (" << W << "x" << H << " px, " << regions.size() << " regions, " << cells.size()
              << " cells)\n";
  }
  return kExitOk;
}

}  // namespace

void AddChangesCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto* changes = app.add_subcommand("changes", "change reports: list, review, export, render, score");
  changes->require_subcommand(1);
  AddChangesScoreCommand(changes, g, exit_code);
  auto f = std::make_shared<Filters>();
  auto filters = [f](CLI::App* c) {
    c->add_option("--map", f->map, "map id")->required();
    c->add_option("--bbox", f->bbox, "min_x,min_y,max_x,max_y in the map frame (m)");
    c->add_option("--latlon", f->latlon, "min_lat,min_lon,max_lat,max_lon (deg)");
    c->add_option("--since-ns", f->since_ns, "last seen at or after (ns since the Unix epoch)");
    c->add_option("--until-ns", f->until_ns, "first seen at or before (ns)");
    c->add_option("--type", f->type, "added|removed|changed");
    c->add_option("--state", f->state, "candidate|confirmed");
    c->add_option("--review", f->review, "pending|accepted|rejected");
    c->add_option("--min-confidence", f->min_confidence, "[0, 1]");
    c->add_option("--limit", f->limit, "at most this many, paged through (default 100; 0 = all)");
  };
  auto* list = changes->add_subcommand("list", "change regions matching the filters, newest first");
  filters(list);
  list->callback([f, &g, exit_code] { *exit_code = RunList(*f, g); });

  auto id = std::make_shared<std::string>();
  auto map = std::make_shared<std::string>();
  auto comment = std::make_shared<std::string>();
  auto as_report = std::make_shared<bool>(false);
  auto* show = changes->add_subcommand("show", "one region (--map M ID) or a whole report (--report ID)");
  show->add_option("id", *id, "region id (or report id with --report)")->required();
  show->add_option("--map", *map, "map id (for a region)");
  show->add_flag("--report", *as_report, "ID is a report id");
  show->callback([id, map, as_report, &g, exit_code] { *exit_code = RunShow(*map, *id, *as_report, g); });
  for (bool accept : {true, false}) {
    auto* c = changes->add_subcommand(accept ? "accept" : "reject",
                                      accept ? "accept a change region (applied when the map requires review)"
                                             : "reject a change region (its evidence is discarded)");
    c->add_option("id", *id, "region id")->required();
    c->add_option("--map", *map, "map id")->required();
    c->add_option("--comment", *comment, "review comment (<= 4096 bytes)");
    c->callback([id, map, comment, accept, &g, exit_code] { *exit_code = RunReview(*map, *id, *comment, accept, g); });
  }
  auto out = std::make_shared<std::string>();
  auto* ex = changes->add_subcommand("export", "write the matching regions as WGS84 GeoJSON polygons");
  filters(ex);
  ex->add_option("--geojson", *out, "output file (.geojson)")->required();
  ex->callback([f, out, &g, exit_code] { *exit_code = RunExport(*f, *out, g); });
  auto size = std::make_shared<int>(1024);
  auto* render = changes->add_subcommand("render", "PNG of the map around a report or region, changes coloured");
  render->add_option("id", *id, "report id, or a region id of --map")->required();
  render->add_option("--map", *map, "map id")->required();
  render->add_option("--png", *out, "output PNG")->required();
  render->add_option("--size", *size, "longest side in pixels (default 1024)");
  render->callback([id, map, out, size, &g, exit_code] { *exit_code = RunRender(*map, *id, *out, *size, g); });
}

}  // namespace hdmap::cli
