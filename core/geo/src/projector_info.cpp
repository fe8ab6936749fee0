#include "hdmap/core/geo/projector_info.hpp"

#include <GeographicLib/MGRS.hpp>

#include <cmath>
#include <cstdio>
#include <exception>

#include "mgrs_square.hpp"

namespace hdmap::core {
namespace {

std::string Num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.10g", v);
  return buf;
}

Status CheckOrigin(const GeoOrigin& o) {
  if (!std::isfinite(o.latitude_deg)) return Status::InvalidArgument("map_origin.latitude is not finite");
  if (!std::isfinite(o.longitude_deg)) return Status::InvalidArgument("map_origin.longitude is not finite");
  if (!std::isfinite(o.altitude_m)) return Status::InvalidArgument("map_origin.altitude is not finite");
  if (o.latitude_deg < -90.0 || o.latitude_deg > 90.0) {
    return Status::InvalidArgument("map_origin.latitude " + Num(o.latitude_deg) + " is outside [-90, 90] degrees");
  }
  if (o.longitude_deg < -180.0 || o.longitude_deg > 180.0) {
    return Status::InvalidArgument("map_origin.longitude " + Num(o.longitude_deg) + " is outside [-180, 180] degrees");
  }
  return Status::Ok();
}

}  // namespace

namespace geo_internal {

Result<MgrsSquare> ParseMgrsSquare(const std::string& code) {
  if (code.empty()) return Status::InvalidArgument("mgrs_grid is empty (expected a 100 km square such as 54SUE)");
  // Letters and digits only, so the code is a plain YAML scalar and a clean part of messages.
  for (const char c : code) {
    if (!((c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z'))) {
      return Status::InvalidArgument("mgrs_grid '" + code + "' has a character that is not a letter or digit");
    }
  }
  MgrsSquare sq;
  int prec = 0;
  try {
    // centerp = false: the south-west corner of the square, as Autoware's MGRSProjector::reverse.
    GeographicLib::MGRS::Reverse(code, sq.zone, sq.northp, sq.easting0_m, sq.northing0_m, prec, false);
  } catch (const std::exception& e) {
    return Status::InvalidArgument("mgrs_grid '" + code + "' is not a valid MGRS reference: " + e.what());
  }
  if (sq.zone == 0) {
    return Status::InvalidArgument("mgrs_grid '" + code + "' is a polar (UPS) square; only UTM squares are supported");
  }
  if (prec != 0) {
    return Status::InvalidArgument("mgrs_grid '" + code +
                                   "' must name a 100 km square (zone, band and two letters, e.g. 54SUE); got " +
                                   (prec < 0 ? std::string("a grid zone only") : "precision " + std::to_string(prec)));
  }
  return sq;
}

}  // namespace geo_internal

std::string_view ProjectorTypeName(ProjectorType type) {
  switch (type) {
    case ProjectorType::kLocal:
      return "Local";
    case ProjectorType::kLocalCartesian:
      return "LocalCartesian";
    case ProjectorType::kLocalCartesianUtm:
      return "LocalCartesianUTM";
    case ProjectorType::kMgrs:
      return "MGRS";
    case ProjectorType::kTransverseMercator:
      return "TransverseMercator";
  }
  return "?";
}

std::string_view VerticalDatumName(VerticalDatum datum) {
  switch (datum) {
    case VerticalDatum::kWgs84:
      return "WGS84";
    case VerticalDatum::kEgm2008:
      return "EGM2008";
  }
  return "?";
}

Result<ProjectorType> ParseProjectorType(std::string_view name) {
  for (const auto t : {ProjectorType::kLocal, ProjectorType::kLocalCartesian, ProjectorType::kLocalCartesianUtm,
                       ProjectorType::kMgrs, ProjectorType::kTransverseMercator}) {
    if (name == ProjectorTypeName(t)) return t;
  }
  return Status::InvalidArgument("projector_type '" + std::string(name) +
                                 "' is not one of Local, LocalCartesian, LocalCartesianUTM, MGRS, "
                                 "TransverseMercator");
}

Result<VerticalDatum> ParseVerticalDatum(std::string_view name) {
  for (const auto d : {VerticalDatum::kWgs84, VerticalDatum::kEgm2008}) {
    if (name == VerticalDatumName(d)) return d;
  }
  return Status::InvalidArgument("vertical_datum '" + std::string(name) + "' is not one of WGS84, EGM2008");
}

bool UsesMapOrigin(ProjectorType type) {
  return type == ProjectorType::kLocalCartesian || type == ProjectorType::kLocalCartesianUtm ||
         type == ProjectorType::kTransverseMercator;
}
bool UsesMgrsGrid(ProjectorType type) { return type == ProjectorType::kMgrs; }
bool UsesScaleFactor(ProjectorType type) { return type == ProjectorType::kTransverseMercator; }

double EffectiveScaleFactor(const ProjectorInfo& info) {
  switch (info.projector_type) {
    case ProjectorType::kTransverseMercator:
      return info.scale_factor;
    case ProjectorType::kLocalCartesianUtm:
    case ProjectorType::kMgrs:
      return kUtmScaleFactor;
    case ProjectorType::kLocal:
    case ProjectorType::kLocalCartesian:
      return 1.0;
  }
  return 1.0;
}

Status ValidateProjectorInfo(const ProjectorInfo& info) {
  if (UsesMapOrigin(info.projector_type)) HDMAP_RETURN_IF_ERROR(CheckOrigin(info.map_origin));
  switch (info.projector_type) {
    case ProjectorType::kLocal:
    case ProjectorType::kLocalCartesian:
      break;
    case ProjectorType::kLocalCartesianUtm: {
      // The map frame is the UTM zone of the origin; above 84N / below 80S UTM does not apply (UPS).
      const double lat = info.map_origin.latitude_deg;
      if (lat < -80.0 || lat >= 84.0) {
        return Status::InvalidArgument("map_origin.latitude " + Num(lat) +
                                       " is outside UTM coverage [-80, 84) degrees required by LocalCartesianUTM");
      }
      break;
    }
    case ProjectorType::kMgrs: {
      auto sq = geo_internal::ParseMgrsSquare(info.mgrs_grid);
      if (!sq.ok()) return sq.status();
      break;
    }
    case ProjectorType::kTransverseMercator:
      if (!std::isfinite(info.scale_factor) || info.scale_factor <= 0.0) {
        return Status::InvalidArgument("scale_factor " + Num(info.scale_factor) + " must be finite and > 0");
      }
      break;
  }
  return Status::Ok();
}

}  // namespace hdmap::core
