#include "projection.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>

namespace hdmap::server {
namespace {

using core::ProjectorType;
using core::VerticalDatum;

std::string Num(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  std::string s(buf, r.ptr);
  if (s.find_first_of(".e") == std::string::npos && s.find("inf") == std::string::npos &&
      s.find("nan") == std::string::npos) {
    s += ".0";
  }
  return s;
}

Status Bad(const std::string& field, const std::string& what) { return Status::InvalidArgument(field + " " + what); }

Status Finite(double v, const std::string& field) {
  if (!std::isfinite(v)) return Bad(field, "is " + Num(v) + " (must be finite)");
  return Status::Ok();
}

}  // namespace

Result<core::ProjectorInfo> ProjectionFromProto(const hdmap::v1::Projection& p, const std::string& field) {
  core::ProjectorInfo info;
  switch (p.projector_type()) {
    case hdmap::v1::PROJECTOR_LOCAL:
      info.projector_type = ProjectorType::kLocal;
      break;
    case hdmap::v1::PROJECTOR_LOCAL_CARTESIAN:
      info.projector_type = ProjectorType::kLocalCartesian;
      break;
    case hdmap::v1::PROJECTOR_LOCAL_CARTESIAN_UTM:
      info.projector_type = ProjectorType::kLocalCartesianUtm;
      break;
    case hdmap::v1::PROJECTOR_MGRS:
      info.projector_type = ProjectorType::kMgrs;
      break;
    case hdmap::v1::PROJECTOR_TRANSVERSE_MERCATOR:
      info.projector_type = ProjectorType::kTransverseMercator;
      break;
    default:
      return Bad(field + ".projector_type", "is unspecified or unknown (" + std::to_string(p.projector_type()) + ")");
  }
  switch (p.vertical_datum()) {
    case hdmap::v1::VERTICAL_DATUM_UNSPECIFIED:
    case hdmap::v1::VERTICAL_DATUM_WGS84:
      info.vertical_datum = VerticalDatum::kWgs84;
      break;
    case hdmap::v1::VERTICAL_DATUM_EGM2008:
      info.vertical_datum = VerticalDatum::kEgm2008;
      break;
    default:
      return Bad(field + ".vertical_datum", "is unknown (" + std::to_string(p.vertical_datum()) + ")");
  }
  HDMAP_RETURN_IF_ERROR(Finite(p.origin_latitude_deg(), field + ".origin_latitude_deg"));
  HDMAP_RETURN_IF_ERROR(Finite(p.origin_longitude_deg(), field + ".origin_longitude_deg"));
  HDMAP_RETURN_IF_ERROR(Finite(p.origin_altitude_m(), field + ".origin_altitude_m"));
  HDMAP_RETURN_IF_ERROR(Finite(p.scale_factor(), field + ".scale_factor"));
  const bool origin = core::UsesMapOrigin(info.projector_type);
  if (origin) {
    info.map_origin = {p.origin_latitude_deg(), p.origin_longitude_deg(), p.origin_altitude_m()};
  } else if (p.origin_latitude_deg() != 0 || p.origin_longitude_deg() != 0 || p.origin_altitude_m() != 0) {
    return Bad(field + ".origin_latitude_deg", "is set but projector type " +
                                                   std::string(core::ProjectorTypeName(info.projector_type)) +
                                                   " has no map origin");
  }
  if (core::UsesMgrsGrid(info.projector_type)) {
    info.mgrs_grid = p.mgrs_grid();
  } else if (!p.mgrs_grid().empty()) {
    return Bad(field + ".mgrs_grid", "is set but only MGRS maps use it");
  }
  if (core::UsesScaleFactor(info.projector_type)) {
    info.scale_factor = p.scale_factor() == 0 ? core::kUtmScaleFactor : p.scale_factor();
  } else if (p.scale_factor() != 0) {
    return Bad(field + ".scale_factor", "is set but only TransverseMercator maps use it");
  }
  Status st = core::ValidateProjectorInfo(info);
  if (!st.ok()) return Status::InvalidArgument(field + ": " + st.message());
  return info;
}

hdmap::v1::Projection ProjectionToProto(const core::ProjectorInfo& info) {
  hdmap::v1::Projection p;
  switch (info.projector_type) {
    case ProjectorType::kLocal:
      p.set_projector_type(hdmap::v1::PROJECTOR_LOCAL);
      break;
    case ProjectorType::kLocalCartesian:
      p.set_projector_type(hdmap::v1::PROJECTOR_LOCAL_CARTESIAN);
      break;
    case ProjectorType::kLocalCartesianUtm:
      p.set_projector_type(hdmap::v1::PROJECTOR_LOCAL_CARTESIAN_UTM);
      break;
    case ProjectorType::kMgrs:
      p.set_projector_type(hdmap::v1::PROJECTOR_MGRS);
      break;
    case ProjectorType::kTransverseMercator:
      p.set_projector_type(hdmap::v1::PROJECTOR_TRANSVERSE_MERCATOR);
      break;
  }
  p.set_vertical_datum(info.vertical_datum == VerticalDatum::kEgm2008 ? hdmap::v1::VERTICAL_DATUM_EGM2008
                                                                      : hdmap::v1::VERTICAL_DATUM_WGS84);
  if (core::UsesMapOrigin(info.projector_type)) {
    p.set_origin_latitude_deg(info.map_origin.latitude_deg);
    p.set_origin_longitude_deg(info.map_origin.longitude_deg);
    p.set_origin_altitude_m(info.map_origin.altitude_m);
  }
  if (core::UsesMgrsGrid(info.projector_type)) p.set_mgrs_grid(info.mgrs_grid);
  if (core::UsesScaleFactor(info.projector_type)) p.set_scale_factor(info.scale_factor);
  return p;
}

Result<std::optional<MapBoxD>> RegionToMapBox(const hdmap::v1::Region& region, const std::string& field,
                                              const core::ProjectorInfo& projector) {
  if (region.kind_case() == hdmap::v1::Region::KIND_NOT_SET) return std::optional<MapBoxD>();
  if (region.has_map_box()) {
    const auto& b = region.map_box();
    const std::string f = field + ".map_box";
    HDMAP_RETURN_IF_ERROR(Finite(b.min_x(), f + ".min_x"));
    HDMAP_RETURN_IF_ERROR(Finite(b.min_y(), f + ".min_y"));
    HDMAP_RETURN_IF_ERROR(Finite(b.max_x(), f + ".max_x"));
    HDMAP_RETURN_IF_ERROR(Finite(b.max_y(), f + ".max_y"));
    if (b.min_x() > b.max_x()) return Bad(f + ".min_x", "is greater than max_x");
    if (b.min_y() > b.max_y()) return Bad(f + ".min_y", "is greater than max_y");
    return std::optional<MapBoxD>(MapBoxD{b.min_x(), b.min_y(), b.max_x(), b.max_y()});
  }
  const auto& b = region.lat_lon_box();
  const std::string f = field + ".lat_lon_box";
  auto lat = [&](double v, const std::string& name) -> Status {
    HDMAP_RETURN_IF_ERROR(Finite(v, f + "." + name));
    if (v < -90 || v > 90) return Bad(f + "." + name, "is " + Num(v) + " deg, outside [-90, 90]");
    return Status::Ok();
  };
  auto lon = [&](double v, const std::string& name) -> Status {
    HDMAP_RETURN_IF_ERROR(Finite(v, f + "." + name));
    if (v < -180 || v > 180) return Bad(f + "." + name, "is " + Num(v) + " deg, outside [-180, 180]");
    return Status::Ok();
  };
  HDMAP_RETURN_IF_ERROR(lat(b.min_lat_deg(), "min_lat_deg"));
  HDMAP_RETURN_IF_ERROR(lat(b.max_lat_deg(), "max_lat_deg"));
  HDMAP_RETURN_IF_ERROR(lon(b.min_lon_deg(), "min_lon_deg"));
  HDMAP_RETURN_IF_ERROR(lon(b.max_lon_deg(), "max_lon_deg"));
  if (b.min_lat_deg() > b.max_lat_deg()) return Bad(f + ".min_lat_deg", "is greater than max_lat_deg");
  if (b.min_lon_deg() > b.max_lon_deg()) return Bad(f + ".min_lon_deg", "is greater than max_lon_deg");
  if (projector.projector_type == ProjectorType::kLocal) {
    return Status::FailedPrecondition(f + ": the map is not geo-referenced (projector_type Local); use map_box");
  }
  auto proj = core::MapProjector::Create(projector);
  if (!proj.ok()) return Status::FailedPrecondition(f + ": " + proj.status().message());
  MapBoxD box{INFINITY, INFINITY, -INFINITY, -INFINITY};
  for (int i = 0; i <= 2; ++i) {
    for (int j = 0; j <= 2; ++j) {
      const double la = b.min_lat_deg() + 0.5 * i * (b.max_lat_deg() - b.min_lat_deg());
      const double lo = b.min_lon_deg() + 0.5 * j * (b.max_lon_deg() - b.min_lon_deg());
      auto p = proj->Forward(la, lo, projector.map_origin.altitude_m);
      if (!p.ok()) return Status::InvalidArgument(f + ": " + p.status().message());
      box.min_x = std::min(box.min_x, p->x());
      box.min_y = std::min(box.min_y, p->y());
      box.max_x = std::max(box.max_x, p->x());
      box.max_y = std::max(box.max_y, p->y());
    }
  }
  return std::optional<MapBoxD>(box);
}

}  // namespace hdmap::server
