#include "hdmap/core/geo/map_projector.hpp"

#include <GeographicLib/Constants.hpp>
#include <GeographicLib/Ellipsoid.hpp>
#include <GeographicLib/LocalCartesian.hpp>
#include <GeographicLib/Math.hpp>
#include <GeographicLib/TransverseMercator.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include <cmath>
#include <cstdio>
#include <exception>
#include <numbers>
#include <optional>
#include <vector>

#include "mgrs_square.hpp"

namespace hdmap::core {
namespace {

// GeographicLib's extended UTM limits (UTMUPS::CheckCoords with mgrslimits = false: the MGRS
// limits widened by one 100 km tile). UTMUPS::Forward with a forced zone applies them in the
// point's own hemisphere; after moving the point to the frame's hemisphere (a 10,000 km shift)
// the same ranges hold in the frame's hemisphere, so Reverse checks these.
constexpr double kUtmMinEastingM = 0.0;
constexpr double kUtmMaxEastingM = 1000e3;
constexpr double kUtmNorthMinNorthingM = -9100e3;
constexpr double kUtmNorthMaxNorthingM = 9600e3;
constexpr double kUtmSouthMinNorthingM = 900e3;
constexpr double kUtmSouthMaxNorthingM = 19600e3;
// UTMUPS::Forward refuses points more than 60 degrees of longitude from the central meridian;
// the TransverseMercator frame uses the same bound, plus the UTM half-width in easting.
constexpr double kMaxDeltaLonDeg = 60.0;
constexpr double kTmMaxHalfWidthM = 500e3;  // |x| / k0

std::string Num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.10g", v);
  return buf;
}

std::string LatLonText(double lat, double lon) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), "(%.10g, %.10g)", lat, lon);
  return buf;
}

Status CheckLatLon(double lat_deg, double lon_deg) {
  if (!std::isfinite(lat_deg)) return Status::InvalidArgument("latitude_deg is not finite");
  if (!std::isfinite(lon_deg)) return Status::InvalidArgument("longitude_deg is not finite");
  if (lat_deg < -90.0 || lat_deg > 90.0) {
    return Status::InvalidArgument("latitude_deg " + Num(lat_deg) + " is outside [-90, 90]");
  }
  if (lon_deg < -180.0 || lon_deg > 180.0) {
    return Status::InvalidArgument("longitude_deg " + Num(lon_deg) + " is outside [-180, 180]");
  }
  return Status::Ok();
}

std::string ZoneText(int zone, bool northp) { return std::to_string(zone) + (northp ? "N" : "S"); }

Mat3 RotZ(double angle_rad) { return Eigen::AngleAxisd(angle_rad, Vec3::UnitZ()).toRotationMatrix(); }

// Grid coordinates of a point in a projected frame, with convergence and point scale.
struct GridPoint {
  double x = 0.0;
  double y = 0.0;
  double gamma_deg = 0.0;
  double k = 1.0;
};

struct LatLon {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
};

constexpr double kDegToRad = std::numbers::pi / 180.0;

}  // namespace

struct MapProjector::Impl {
  enum class Kind { kLocalCartesian, kUtm, kTransverseMercator };

  ProjectorInfo info;
  Kind kind = Kind::kLocalCartesian;
  std::shared_ptr<const GeoidModel> geoid;  // set only for EGM2008

  // LocalCartesian.
  std::optional<GeographicLib::LocalCartesian> lc;
  // LocalCartesianUTM and MGRS: the frame's UTM zone and the offset subtracted from UTM.
  int zone = 0;
  bool northp = true;
  double easting0_m = 0.0;
  double northing0_m = 0.0;
  // TransverseMercator.
  std::optional<GeographicLib::TransverseMercator> tm;
  double lon0_deg = 0.0;
  double k0 = 1.0;
  double tm_northing0_m = 0.0;
  // Projected frames: map z = height in the vertical datum − z_offset_m.
  double z_offset_m = 0.0;

  // h (WGS84 ellipsoidal) → height in the map's vertical datum.
  Result<double> DatumHeight(double lat, double lon, double h) const {
    if (!geoid) return h;
    HDMAP_ASSIGN_OR_RETURN(const double n, geoid->GeoidHeightM(lat, lon));
    if (!std::isfinite(n)) return Status::Internal("geoid model returned a non-finite undulation");
    return h - n;
  }
  // Height in the map's vertical datum → h (WGS84 ellipsoidal).
  Result<double> EllipsoidalHeight(double lat, double lon, double datum_h) const {
    if (!geoid) return datum_h;
    HDMAP_ASSIGN_OR_RETURN(const double n, geoid->GeoidHeightM(lat, lon));
    if (!std::isfinite(n)) return Status::Internal("geoid model returned a non-finite undulation");
    return datum_h + n;
  }

  // Grid coordinates (offset removed) of a valid latitude/longitude.
  Result<GridPoint> Grid(double lat, double lon) const {
    GridPoint g;
    if (kind == Kind::kUtm) {
      int zone_out = 0;
      bool northp_out = true;
      double e = 0.0, n = 0.0;
      try {
        GeographicLib::UTMUPS::Forward(lat, lon, zone_out, northp_out, e, n, g.gamma_deg, g.k, zone);
      } catch (const std::exception& ex) {
        return Status::InvalidArgument("latitude_deg/longitude_deg " + LatLonText(lat, lon) +
                                       " is outside the valid range of UTM zone " + ZoneText(zone, northp) + ": " +
                                       ex.what());
      }
      // Carry the point into the frame's hemisphere (what UTMUPS::Transfer does).
      if (northp_out != northp) n += northp ? -GeographicLib::UTMUPS::UTMShift() : GeographicLib::UTMUPS::UTMShift();
      g.x = e - easting0_m;
      g.y = n - northing0_m;
      return g;
    }
    // Transverse Mercator about the origin's meridian.
    const double dlon = GeographicLib::Math::AngDiff(lon0_deg, lon);
    if (std::abs(dlon) > kMaxDeltaLonDeg) {
      return Status::InvalidArgument("longitude_deg " + Num(lon) + " is more than " + Num(kMaxDeltaLonDeg) +
                                     " degrees from the central meridian " + Num(lon0_deg) +
                                     " of the TransverseMercator frame");
    }
    tm->Forward(lon0_deg, lat, lon, g.x, g.y, g.gamma_deg, g.k);
    if (!(std::abs(g.x) / k0 <= kTmMaxHalfWidthM)) {
      return Status::InvalidArgument("latitude_deg/longitude_deg " + LatLonText(lat, lon) + " is " +
                                     Num(std::abs(g.x) / k0 / 1e3) +
                                     " km from the central meridian of the TransverseMercator frame; the limit is " +
                                     Num(kTmMaxHalfWidthM / 1e3) + " km");
    }
    g.y -= tm_northing0_m;
    return g;
  }

  Status CheckLocalRange(const Vec3& xyz, const std::string& what) const {
    const double r = xyz.norm();
    if (!(r <= kMaxLocalCartesianRangeM)) {
      return Status::InvalidArgument(
          what + " is " + Num(r / 1e3) + " km from the LocalCartesian origin; the limit is " +
          Num(kMaxLocalCartesianRangeM / 1e3) + " km (use a UTM-based frame for larger maps)");
    }
    return Status::Ok();
  }

  // Latitude/longitude of map (x, y) in a projected frame, or INVALID_ARGUMENT naming the field.
  Result<LatLon> InverseGrid(double x, double y) const {
    double gamma_deg = 0.0, k = 1.0;
    double lat = 0.0, lon = 0.0;
    if (kind == Kind::kUtm) {
      const double e = x + easting0_m;
      const double n = y + northing0_m;
      const double n_min = northp ? kUtmNorthMinNorthingM : kUtmSouthMinNorthingM;
      const double n_max = northp ? kUtmNorthMaxNorthingM : kUtmSouthMaxNorthingM;
      if (!(e >= kUtmMinEastingM && e <= kUtmMaxEastingM)) {
        return Status::InvalidArgument("map_xyz.x " + Num(x) + " (easting " + Num(e / 1e3) +
                                       " km) is outside UTM zone " + ZoneText(zone, northp) + "'s range [" +
                                       Num(kUtmMinEastingM / 1e3) + ", " + Num(kUtmMaxEastingM / 1e3) + "] km");
      }
      if (!(n >= n_min && n <= n_max)) {
        return Status::InvalidArgument("map_xyz.y " + Num(y) + " (northing " + Num(n / 1e3) +
                                       " km) is outside UTM zone " + ZoneText(zone, northp) + "'s range [" +
                                       Num(n_min / 1e3) + ", " + Num(n_max / 1e3) + "] km");
      }
      try {
        GeographicLib::UTMUPS::Reverse(zone, northp, e, n, lat, lon, gamma_deg, k);
      } catch (const std::exception& ex) {
        return Status::InvalidArgument("map_xyz (" + Num(x) + ", " + Num(y) + ") is outside UTM zone " +
                                       ZoneText(zone, northp) + ": " + ex.what());
      }
      const double cm = 6.0 * zone - 183.0;  // UTM zone central meridian (deg)
      if (std::abs(GeographicLib::Math::AngDiff(cm, lon)) > kMaxDeltaLonDeg) {
        return Status::InvalidArgument("map_xyz (" + Num(x) + ", " + Num(y) + ") maps to longitude " + Num(lon) +
                                       ", more than " + Num(kMaxDeltaLonDeg) + " degrees from UTM zone " +
                                       ZoneText(zone, northp) + "'s central meridian");
      }
      return LatLon{lat, lon};
    }
    if (!(std::abs(x) / k0 <= kTmMaxHalfWidthM)) {
      return Status::InvalidArgument("map_xyz.x " + Num(x) + " is more than " + Num(kTmMaxHalfWidthM / 1e3) +
                                     " km (/ scale_factor) from the central meridian of the TransverseMercator frame");
    }
    const double ty = y + tm_northing0_m;
    const double quarter_meridian = GeographicLib::Ellipsoid::WGS84().QuarterMeridian();
    if (!(std::abs(ty) / k0 <= quarter_meridian)) {
      return Status::InvalidArgument("map_xyz.y " + Num(y) + " is beyond the pole of the TransverseMercator frame");
    }
    tm->Reverse(lon0_deg, x, ty, lat, lon, gamma_deg, k);
    if (std::abs(GeographicLib::Math::AngDiff(lon0_deg, lon)) > kMaxDeltaLonDeg) {
      return Status::InvalidArgument("map_xyz (" + Num(x) + ", " + Num(y) + ") maps to longitude " + Num(lon) +
                                     ", more than " + Num(kMaxDeltaLonDeg) +
                                     " degrees from the central meridian of the TransverseMercator frame");
    }
    return LatLon{lat, lon};
  }

  // The LocalCartesian rotation matrix M (v_map = M · v_enu at the point), row-major.
  Mat3 LocalCartesianRotation(double lat, double lon) const {
    std::vector<double> m(9);
    double x = 0.0, y = 0.0, z = 0.0;
    lc->Forward(lat, lon, 0.0, x, y, z, m);
    Mat3 r;
    r << m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8];
    return r;
  }
};

Result<MapProjector> MapProjector::Create(const ProjectorInfo& info, std::shared_ptr<const GeoidModel> geoid) {
  HDMAP_RETURN_IF_ERROR(ValidateProjectorInfo(info));
  if (info.projector_type == ProjectorType::kLocal) {
    return Status::FailedPrecondition(
        "projector_type Local has no geo-reference: WGS84 <-> map conversion is unavailable for this map");
  }
  auto impl = std::make_shared<Impl>();
  impl->info = info;
  if (info.vertical_datum == VerticalDatum::kEgm2008) {
    if (!geoid) {
      return Status::FailedPrecondition(
          "vertical_datum EGM2008 needs a geoid model, and none is configured. Debian ships no geoid data: "
          "install one with `geographiclib-get-geoids egm2008-1` (or egm2008-2_5 / egm2008-5) and configure "
          "the path of its .pgm file, or use a map with vertical_datum WGS84 (ellipsoidal heights)");
    }
    impl->geoid = std::move(geoid);
  }
  const GeoOrigin& o = info.map_origin;
  try {
    switch (info.projector_type) {
      case ProjectorType::kLocal:
        break;  // handled above
      case ProjectorType::kLocalCartesian: {
        impl->kind = Impl::Kind::kLocalCartesian;
        // The origin altitude is in the map's vertical datum; ENU is built on the ellipsoid.
        auto h0 = impl->EllipsoidalHeight(o.latitude_deg, o.longitude_deg, o.altitude_m);
        if (!h0.ok()) return h0.status().WithContext("map_origin");
        impl->lc.emplace(o.latitude_deg, o.longitude_deg, *h0, GeographicLib::Geocentric::WGS84());
        break;
      }
      case ProjectorType::kLocalCartesianUtm: {
        // lanelet2's UtmProjector (used by Autoware): the origin's standard zone and hemisphere,
        // UTM coordinates minus the origin's UTM coordinates.
        impl->kind = Impl::Kind::kUtm;
        int zone = 0;
        bool northp = true;
        double gamma = 0.0, k = 0.0;
        GeographicLib::UTMUPS::Forward(o.latitude_deg, o.longitude_deg, zone, northp, impl->easting0_m,
                                       impl->northing0_m, gamma, k);
        impl->zone = zone;
        impl->northp = northp;
        impl->z_offset_m = o.altitude_m;
        break;
      }
      case ProjectorType::kMgrs: {
        HDMAP_ASSIGN_OR_RETURN(const geo_internal::MgrsSquare sq, geo_internal::ParseMgrsSquare(info.mgrs_grid));
        impl->kind = Impl::Kind::kUtm;
        impl->zone = sq.zone;
        impl->northp = sq.northp;
        impl->easting0_m = sq.easting0_m;
        impl->northing0_m = sq.northing0_m;
        impl->z_offset_m = 0.0;  // Autoware: MGRS ignores altitude
        break;
      }
      case ProjectorType::kTransverseMercator: {
        // autoware_lanelet2_extension's TransverseMercatorProjector: central meridian = origin
        // longitude (so x = 0 there), no false easting, y minus the origin's northing.
        impl->kind = Impl::Kind::kTransverseMercator;
        impl->k0 = info.scale_factor;
        impl->tm.emplace(GeographicLib::Constants::WGS84_a(), GeographicLib::Constants::WGS84_f(), impl->k0);
        impl->lon0_deg = o.longitude_deg;
        double x0 = 0.0;
        impl->tm->Forward(impl->lon0_deg, o.latitude_deg, o.longitude_deg, x0, impl->tm_northing0_m);
        impl->z_offset_m = o.altitude_m;
        break;
      }
    }
  } catch (const std::exception& e) {
    return Status::InvalidArgument(std::string("cannot set up projector ") +
                                   std::string(ProjectorTypeName(info.projector_type)) + ": " + e.what());
  }
  return MapProjector(std::move(impl));
}

const ProjectorInfo& MapProjector::info() const { return impl_->info; }

std::string MapProjector::Describe() const {
  const Impl& m = *impl_;
  std::string s(ProjectorTypeName(m.info.projector_type));
  if (m.kind == Impl::Kind::kUtm) s += ", UTM zone " + ZoneText(m.zone, m.northp);
  if (m.info.projector_type == ProjectorType::kMgrs) s += ", grid " + m.info.mgrs_grid;
  if (UsesMapOrigin(m.info.projector_type)) {
    s += ", origin (" + Num(m.info.map_origin.latitude_deg) + ", " + Num(m.info.map_origin.longitude_deg) + ", " +
         Num(m.info.map_origin.altitude_m) + ")";
  }
  if (m.kind == Impl::Kind::kTransverseMercator) s += ", k0 " + Num(m.k0);
  s += ", ";
  s += VerticalDatumName(m.info.vertical_datum);
  if (m.geoid) s += " via " + m.geoid->Description();
  return s;
}

Result<Vec3> MapProjector::Forward(double lat_deg, double lon_deg, double height_m) const {
  HDMAP_RETURN_IF_ERROR(CheckLatLon(lat_deg, lon_deg));
  if (!std::isfinite(height_m)) return Status::InvalidArgument("height_m is not finite");
  const Impl& m = *impl_;
  if (m.kind == Impl::Kind::kLocalCartesian) {
    Vec3 p;
    m.lc->Forward(lat_deg, lon_deg, height_m, p.x(), p.y(), p.z());
    HDMAP_RETURN_IF_ERROR(m.CheckLocalRange(p, "latitude_deg/longitude_deg/height_m " + LatLonText(lat_deg, lon_deg)));
    return p;
  }
  HDMAP_ASSIGN_OR_RETURN(const GridPoint g, m.Grid(lat_deg, lon_deg));
  HDMAP_ASSIGN_OR_RETURN(const double h_datum, m.DatumHeight(lat_deg, lon_deg, height_m));
  return Vec3(g.x, g.y, h_datum - m.z_offset_m);
}

Result<Vec3> MapProjector::Forward(const Geodetic& geodetic) const {
  return Forward(geodetic.lat_deg, geodetic.lon_deg, geodetic.height_m);
}

Result<Geodetic> MapProjector::Reverse(const Vec3& map_xyz) const {
  if (!std::isfinite(map_xyz.x())) return Status::InvalidArgument("map_xyz.x is not finite");
  if (!std::isfinite(map_xyz.y())) return Status::InvalidArgument("map_xyz.y is not finite");
  if (!std::isfinite(map_xyz.z())) return Status::InvalidArgument("map_xyz.z is not finite");
  const Impl& m = *impl_;
  Geodetic out;
  if (m.kind == Impl::Kind::kLocalCartesian) {
    HDMAP_RETURN_IF_ERROR(m.CheckLocalRange(map_xyz, "map_xyz"));
    m.lc->Reverse(map_xyz.x(), map_xyz.y(), map_xyz.z(), out.lat_deg, out.lon_deg, out.height_m);
    return out;
  }
  HDMAP_ASSIGN_OR_RETURN(const LatLon ll, m.InverseGrid(map_xyz.x(), map_xyz.y()));
  out.lat_deg = ll.lat_deg;
  out.lon_deg = ll.lon_deg;
  HDMAP_ASSIGN_OR_RETURN(out.height_m, m.EllipsoidalHeight(out.lat_deg, out.lon_deg, map_xyz.z() + m.z_offset_m));
  return out;
}

Result<double> MapProjector::GridConvergenceRad(double lat_deg, double lon_deg) const {
  HDMAP_RETURN_IF_ERROR(CheckLatLon(lat_deg, lon_deg));
  const Impl& m = *impl_;
  if (m.kind == Impl::Kind::kLocalCartesian) {
    // True north at the point, expressed in the map frame, is column 1 of M; γ is the clockwise
    // angle from it to the map's +y axis.
    HDMAP_RETURN_IF_ERROR(Forward(lat_deg, lon_deg, 0.0).status());
    const Mat3 r = m.LocalCartesianRotation(lat_deg, lon_deg);
    return std::atan2(-r(0, 1), r(1, 1));
  }
  HDMAP_ASSIGN_OR_RETURN(const GridPoint g, m.Grid(lat_deg, lon_deg));
  return g.gamma_deg * kDegToRad;
}

Result<double> MapProjector::GridScale(double lat_deg, double lon_deg) const {
  HDMAP_RETURN_IF_ERROR(CheckLatLon(lat_deg, lon_deg));
  const Impl& m = *impl_;
  if (m.kind == Impl::Kind::kLocalCartesian) {
    HDMAP_RETURN_IF_ERROR(Forward(lat_deg, lon_deg, 0.0).status());
    return 1.0;
  }
  HDMAP_ASSIGN_OR_RETURN(const GridPoint g, m.Grid(lat_deg, lon_deg));
  return g.k;
}

Result<Mat3> MapProjector::RotationMapFromEnu(double lat_deg, double lon_deg) const {
  HDMAP_RETURN_IF_ERROR(CheckLatLon(lat_deg, lon_deg));
  const Impl& m = *impl_;
  if (m.kind == Impl::Kind::kLocalCartesian) {
    HDMAP_RETURN_IF_ERROR(Forward(lat_deg, lon_deg, 0.0).status());
    return m.LocalCartesianRotation(lat_deg, lon_deg);
  }
  HDMAP_ASSIGN_OR_RETURN(const GridPoint g, m.Grid(lat_deg, lon_deg));
  return RotZ(g.gamma_deg * kDegToRad);
}

}  // namespace hdmap::core
