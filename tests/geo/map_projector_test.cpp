// map_projector_test: hdmap::core::MapProjector against GeographicLib's published examples, Autoware's
// projector definitions, round trips (< 1 mm) and input validation.
//
// Published values used (GeographicLib man pages, geographiclib/geographiclib man/*.pod, also at
// https://geographiclib.sourceforge.io/C++/doc/GeoConvert.1.html and CartConvert.1.html):
//  [CartConvert EXAMPLES]  echo 33.3 44.4 6000 | CartConvert -l 33 44 20  =>  37288.97 33374.29 5783.64
//  [GeoConvert EXAMPLES]   echo 38SMB4488 | GeoConvert -u  =>  38n 444500 3688500
//                          echo 38SMB4488 | GeoConvert     =>  33.33424 44.40363
//  [GeoConvert DESCRIPTION] the same point written as "33.3 44.4" and "38n 444140.54 3684706.36"
//                          (Baghdad; also given as MGRS 38SMB44140847064)
//  [GeoConvert ZONE]       echo -1 3 | GeoConvert -u -z 31n  =>  31n 500000 -110530
//                          echo -1 3 | GeoConvert -u         =>  31s 500000 9889470
//                          79.9S 6.1E  =  32CMS4324728161 (standard zone 32) = 31CEM6066227959 (zone 31)
#include <gtest/gtest.h>

#include <GeographicLib/Geodesic.hpp>
#include <GeographicLib/LocalCartesian.hpp>
#include <GeographicLib/TransverseMercatorExact.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <string>
#include <thread>
#include <vector>

#include "hdmap/core/geo/map_projector.hpp"

namespace hdmap::core {
namespace {

constexpr double kRoundTripTolM = 1e-3;  // the bound
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

ProjectorInfo LocalCartesian(double lat, double lon, double alt = 0.0) {
  ProjectorInfo i;
  i.projector_type = ProjectorType::kLocalCartesian;
  i.map_origin = {lat, lon, alt};
  return i;
}
ProjectorInfo LocalCartesianUtm(double lat, double lon, double alt = 0.0) {
  ProjectorInfo i = LocalCartesian(lat, lon, alt);
  i.projector_type = ProjectorType::kLocalCartesianUtm;
  return i;
}
ProjectorInfo Mgrs(const std::string& grid) {
  ProjectorInfo i;
  i.projector_type = ProjectorType::kMgrs;
  i.mgrs_grid = grid;
  return i;
}
ProjectorInfo TransverseMercator(double lat, double lon, double k0 = kUtmScaleFactor, double alt = 0.0) {
  ProjectorInfo i = LocalCartesian(lat, lon, alt);
  i.projector_type = ProjectorType::kTransverseMercator;
  i.scale_factor = k0;
  return i;
}

MapProjector MustCreate(const ProjectorInfo& info) {
  auto p = MapProjector::Create(info);
  EXPECT_TRUE(p.ok()) << p.status().ToString();
  return std::move(p).value();
}

Vec3 MustForward(const MapProjector& p, double lat, double lon, double h) {
  auto r = p.Forward(lat, lon, h);
  EXPECT_TRUE(r.ok()) << r.status().ToString();
  return r.ok() ? *r : Vec3::Constant(kNaN);
}

// Distance (m) between two geodetic points, measured in an ENU frame at `a` (exact for the mm scale).
double GeodeticDistanceM(const Geodetic& a, const Geodetic& b) {
  const GeographicLib::LocalCartesian enu(a.lat_deg, a.lon_deg, a.height_m);
  double x = 0, y = 0, z = 0;
  enu.Forward(b.lat_deg, b.lon_deg, b.height_m, x, y, z);
  return std::sqrt(x * x + y * y + z * z);
}

// A geodetic point `east_m`/`north_m` from (lat, lon) along the ellipsoid (GeographicLib geodesic).
Geodetic Offset(double lat, double lon, double east_m, double north_m, double h) {
  const double dist = std::hypot(east_m, north_m);
  Geodetic g{lat, lon, h};
  if (dist == 0.0) return g;
  const double azi = std::atan2(east_m, north_m) * 180.0 / std::numbers::pi;
  GeographicLib::Geodesic::WGS84().Direct(lat, lon, azi, dist, g.lat_deg, g.lon_deg);
  return g;
}

void ExpectError(const Status& s, StatusCode code, const std::string& needle) {
  EXPECT_EQ(s.code(), code) << s.ToString();
  EXPECT_NE(s.message().find(needle), std::string::npos) << "'" << needle << "' not in: " << s.message();
}

// ---------------------------------------------------------------------------------------------
// Published GeographicLib values

TEST(MapProjectorPublished, LocalCartesianMatchesCartConvertExample) {
  // CartConvert(1) EXAMPLES: origin 33 44 20; 33.3 44.4 6000 => 37288.97 33374.29 5783.64. The page
  // prints 2 decimals (z is 5783.6466, shown as .64), so the bound is one unit of the last digit.
  const MapProjector p = MustCreate(LocalCartesian(33.0, 44.0, 20.0));
  const Vec3 v = MustForward(p, 33.3, 44.4, 6000.0);
  EXPECT_NEAR(v.x(), 37288.97, 0.01);
  EXPECT_NEAR(v.y(), 33374.29, 0.01);
  EXPECT_NEAR(v.z(), 5783.64, 0.01);
  auto back = p.Reverse(Vec3(37288.97, 33374.29, 5783.64));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_LT(GeodeticDistanceM(*back, {33.3, 44.4, 6000.0}), 0.01);  // the printed values' rounding
}

TEST(MapProjectorPublished, MgrsMatchesGeoConvertExamples) {
  // Map frame = metres from the SW corner of 38SMB (zone 38n, easting 400 km, northing 3600 km).
  const MapProjector p = MustCreate(Mgrs("38SMB"));
  // GeoConvert DESCRIPTION: 33.3 44.4 == 38n 444140.54 3684706.36.
  const Vec3 baghdad = MustForward(p, 33.3, 44.4, 0.0);
  EXPECT_NEAR(baghdad.x(), 44140.54, 0.006);
  EXPECT_NEAR(baghdad.y(), 84706.36, 0.006);
  // GeoConvert EXAMPLES: the centre of 38SMB4488 is 38n 444500 3688500 = 33.33424 44.40363 (5 decimals).
  auto g = p.Reverse(Vec3(44500.0, 88500.0, 12.5));
  ASSERT_TRUE(g.ok()) << g.status().ToString();
  EXPECT_NEAR(g->lat_deg, 33.33424, 0.5e-5);
  EXPECT_NEAR(g->lon_deg, 44.40363, 0.5e-5);
  EXPECT_DOUBLE_EQ(g->height_m, 12.5);  // MGRS: z is the height itself (WGS84)
  const Vec3 c = MustForward(p, 33.33424, 44.40363, 0.0);
  EXPECT_NEAR(c.x(), 44500.0, 0.6);  // 0.5e-5 deg of rounding is up to 0.56 m
  EXPECT_NEAR(c.y(), 88500.0, 0.6);
}

TEST(MapProjectorPublished, MgrsUsesTheGridsZoneEvenInTheNeighbouringZone) {
  // GeoConvert ZONE: 79.9S 6.1E is 32CMS4324728161 in its standard zone 32 and 31CEM6066227959 in
  // zone 31. MGRS truncates, so the 1 m digits bound the map coordinates from below.
  const Vec3 in32 = MustForward(MustCreate(Mgrs("32CMS")), -79.9, 6.1, 0.0);
  EXPECT_GE(in32.x(), 43247.0);
  EXPECT_LT(in32.x(), 43248.0);
  EXPECT_GE(in32.y(), 28161.0);
  EXPECT_LT(in32.y(), 28162.0);
  const Vec3 in31 = MustForward(MustCreate(Mgrs("31CEM")), -79.9, 6.1, 0.0);
  EXPECT_GE(in31.x(), 60662.0);
  EXPECT_LT(in31.x(), 60663.0);
  EXPECT_GE(in31.y(), 27959.0);
  EXPECT_LT(in31.y(), 27960.0);
}

TEST(MapProjectorPublished, LocalCartesianUtmCarriesPointsAcrossTheEquator) {
  // Origin on the equator at zone 31's central meridian: its UTM is exactly 31n 500000 0.
  // GeoConvert ZONE: -1 3 in zone 31n is 31n 500000 -110530.
  const MapProjector p = MustCreate(LocalCartesianUtm(0.0, 3.0));
  const Vec3 v = MustForward(p, -1.0, 3.0, 0.0);
  EXPECT_NEAR(v.x(), 0.0, 1e-6);
  EXPECT_NEAR(v.y(), -110530.0, 0.5);
  auto g = p.Reverse(Vec3(0.0, -110530.0, 0.0));
  ASSERT_TRUE(g.ok()) << g.status().ToString();
  EXPECT_NEAR(g->lat_deg, -1.0, 0.5 / 110e3);
  EXPECT_NEAR(g->lon_deg, 3.0, 1e-9);
  // A southern-hemisphere frame at the same place uses northings with the 10,000 km false
  // northing: GeoConvert gives 31s 500000 9889470 for -1 3.
  const MapProjector s = MustCreate(LocalCartesianUtm(-1.0, 3.0));
  const Vec3 n = MustForward(s, 0.5, 3.0, 0.0);  // a northern point in the southern frame
  double e = 0, nn = 0;
  int zone = 0;
  bool northp = false;
  GeographicLib::UTMUPS::Forward(0.5, 3.0, zone, northp, e, nn);
  EXPECT_NEAR(n.y(), nn + 10e6 - 9889470.0, 0.5);
}

TEST(MapProjectorPublished, TransverseMercatorMatchesUtmExamples) {
  // Autoware's TransverseMercator with the origin on the equator at a UTM central meridian is UTM
  // without the 500 km false easting.
  const MapProjector zone38 = MustCreate(TransverseMercator(0.0, 45.0));
  const Vec3 b = MustForward(zone38, 33.3, 44.4, 0.0);
  EXPECT_NEAR(b.x(), 444140.54 - 500000.0, 0.006);  // GeoConvert: 38n 444140.54 3684706.36
  EXPECT_NEAR(b.y(), 3684706.36, 0.006);
  const MapProjector zone31 = MustCreate(TransverseMercator(0.0, 3.0));
  const Vec3 q = MustForward(zone31, -1.0, 3.0, 0.0);
  EXPECT_NEAR(q.x(), 0.0, 1e-9);
  EXPECT_NEAR(q.y(), -110530.0, 0.5);  // GeoConvert: 31n 500000 -110530
}

// ---------------------------------------------------------------------------------------------
// Autoware's definitions

TEST(MapProjectorAutoware, OriginMapsToZeroForOriginBasedTypes) {
  for (const auto& info : {LocalCartesian(35.6762, 139.6503, 40.0), LocalCartesianUtm(35.6762, 139.6503, 40.0),
                           TransverseMercator(35.6762, 139.6503, kUtmScaleFactor, 40.0)}) {
    const MapProjector p = MustCreate(info);
    const Vec3 v = MustForward(p, 35.6762, 139.6503, 40.0);
    EXPECT_NEAR(v.norm(), 0.0, 1e-9) << p.Describe();
  }
}

TEST(MapProjectorAutoware, LocalCartesianUtmIsUtmMinusTheOriginsUtm) {
  // lanelet2 UtmProjector (useOffset) as used by autoware_geography_utils: x,y = UTM − UTM(origin),
  // z = altitude − map_origin.altitude.
  const double lat0 = 35.6762, lon0 = 139.6503, alt0 = 12.0;
  const MapProjector p = MustCreate(LocalCartesianUtm(lat0, lon0, alt0));
  int zone = 0;
  bool northp = true;
  double e0 = 0, n0 = 0;
  GeographicLib::UTMUPS::Forward(lat0, lon0, zone, northp, e0, n0);
  ASSERT_EQ(zone, 54);
  EXPECT_NE(p.Describe().find("UTM zone 54N"), std::string::npos) << p.Describe();
  for (const auto& g : {Offset(lat0, lon0, 3000, -7000, 55.0), Offset(lat0, lon0, -9000, 9000, -3.0)}) {
    double e = 0, n = 0;
    GeographicLib::UTMUPS::Forward(g.lat_deg, g.lon_deg, zone, northp, e, n);
    const Vec3 v = MustForward(p, g.lat_deg, g.lon_deg, g.height_m);
    EXPECT_EQ(v.x(), e - e0);
    EXPECT_EQ(v.y(), n - n0);
    EXPECT_EQ(v.z(), g.height_m - alt0);
  }
}

TEST(MapProjectorAutoware, MgrsInsideTheSquareIsUtmModulo100km) {
  // autoware_lanelet2_extension MGRSProjector::forward: x = fmod(utm_x, 1e5), y = fmod(utm_y, 1e5), z = ele.
  const MapProjector p = MustCreate(Mgrs("54SUE"));
  for (const auto& g : {Geodetic{35.6762, 139.6503, 40.0}, Geodetic{35.65, 139.75, -2.0}}) {
    int zone = 0;
    bool northp = true;
    double e = 0, n = 0;
    GeographicLib::UTMUPS::Forward(g.lat_deg, g.lon_deg, zone, northp, e, n);
    const Vec3 v = MustForward(p, g.lat_deg, g.lon_deg, g.height_m);
    EXPECT_EQ(v.x(), std::fmod(e, 1e5));  // bit for bit
    EXPECT_EQ(v.y(), std::fmod(n, 1e5));
    EXPECT_EQ(v.z(), g.height_m);
  }
}

TEST(MapProjectorAutoware, TransverseMercatorMatchesTheExactProjectionAutowareUses) {
  // autoware_lanelet2_extension uses TransverseMercatorExact(WGS84, k0) about the origin's
  // longitude with y − y(origin); hdmap uses GeographicLib's 6th-order series (5 nm accurate).
  const double lat0 = 35.6762, lon0 = 139.6503;
  for (const double k0 : {0.9996, 1.0}) {
    const MapProjector p = MustCreate(TransverseMercator(lat0, lon0, k0));
    const GeographicLib::TransverseMercatorExact exact(GeographicLib::Constants::WGS84_a(),
                                                       GeographicLib::Constants::WGS84_f(), k0);
    double x0 = 0, y0 = 0;
    exact.Forward(lon0, lat0, lon0, x0, y0);
    double max_diff = 0.0;
    for (double de = -200e3; de <= 200e3; de += 50e3) {
      for (double dn = -200e3; dn <= 200e3; dn += 50e3) {
        const Geodetic g = Offset(lat0, lon0, de, dn, 0.0);
        double x = 0, y = 0;
        exact.Forward(lon0, g.lat_deg, g.lon_deg, x, y);
        const Vec3 v = MustForward(p, g.lat_deg, g.lon_deg, 0.0);
        max_diff = std::max(max_diff, std::hypot(v.x() - x, v.y() - (y - y0)));
      }
    }
    EXPECT_LT(max_diff, 1e-6) << "k0 " << k0;
  }
}

TEST(MapProjectorAutoware, TransverseMercatorScalesLinearlyWithScaleFactor) {
  const MapProjector utm_k = MustCreate(TransverseMercator(35.0, 139.0, 0.9996));
  const MapProjector unit_k = MustCreate(TransverseMercator(35.0, 139.0, 1.0));
  const Vec3 a = MustForward(utm_k, 35.05, 139.08, 0.0);
  const Vec3 b = MustForward(unit_k, 35.05, 139.08, 0.0);
  EXPECT_NEAR(a.x() / 0.9996, b.x(), 1e-6);
  EXPECT_NEAR(a.y() / 0.9996, b.y(), 1e-6);
}

TEST(MapProjectorAutoware, LocalCartesianZIsEnuUpNotHeightDifference) {
  // Documented difference from autoware_geography_utils, which overwrites z with h − altitude:
  // hdmap keeps GeographicLib's rigid ENU frame, so 10 km away at the same height z ≈ −d²/2R.
  const MapProjector p = MustCreate(LocalCartesian(35.6762, 139.6503, 0.0));
  const Geodetic g = Offset(35.6762, 139.6503, 10e3, 0.0, 0.0);
  const Vec3 v = MustForward(p, g.lat_deg, g.lon_deg, 0.0);
  EXPECT_LT(v.z(), -7.0);
  EXPECT_GT(v.z(), -8.5);
}

// ---------------------------------------------------------------------------------------------
// Round trips

struct Site {
  const char* name;
  double lat, lon;
  const char* mgrs;  // the 100 km square containing the site
};
// Tokyo (Autoware's README origin), Sydney, near the antimeridian (points cross 180°), Helsinki,
// and just north of the equator (points cross into the southern hemisphere).
const Site kSites[] = {{"tokyo", 35.6762, 139.6503, "54SUE"},
                       {"sydney", -33.8688, 151.2093, "56HLH"},
                       {"fiji", -17.7134, 179.95, "60KZF"},
                       {"helsinki", 60.17, 24.94, "35VLG"},
                       {"equator", 0.05, -78.5, "17NQA"}};

std::vector<ProjectorInfo> AllTypesAt(const Site& s) {
  return {LocalCartesian(s.lat, s.lon, 35.0), LocalCartesianUtm(s.lat, s.lon, 35.0), Mgrs(s.mgrs),
          TransverseMercator(s.lat, s.lon, kUtmScaleFactor, 35.0), TransverseMercator(s.lat, s.lon, 1.0, 0.0)};
}

TEST(MapProjectorRoundTrip, SubMillimetreForEveryTypeWithin10km) {
  double worst_geo_m = 0.0, worst_map_m = 0.0;
  int points = 0;
  for (const Site& s : kSites) {
    for (const ProjectorInfo& info : AllTypesAt(s)) {
      const MapProjector p = MustCreate(info);
      for (const double de : {-10e3, -5e3, -1e3, 0.0, 1e3, 5e3, 10e3}) {
        for (const double dn : {-10e3, -5e3, -1e3, 0.0, 1e3, 5e3, 10e3}) {
          for (const double h : {-60.0, 0.0, 250.0, 3000.0}) {
            const Geodetic g = Offset(s.lat, s.lon, de, dn, h);
            const Vec3 v = MustForward(p, g.lat_deg, g.lon_deg, g.height_m);
            auto back = p.Reverse(v);
            ASSERT_TRUE(back.ok()) << s.name << " " << p.Describe() << ": " << back.status().ToString();
            const double geo_err = GeodeticDistanceM(g, *back);
            const Vec3 again = MustForward(p, back->lat_deg, back->lon_deg, back->height_m);
            const double map_err = (again - v).norm();
            EXPECT_LT(geo_err, kRoundTripTolM) << s.name << " " << p.Describe() << " de " << de << " dn " << dn;
            EXPECT_LT(map_err, kRoundTripTolM) << s.name << " " << p.Describe() << " de " << de << " dn " << dn;
            worst_geo_m = std::max(worst_geo_m, geo_err);
            worst_map_m = std::max(worst_map_m, map_err);
            ++points;
          }
        }
      }
    }
  }
  std::printf("[round trip] %d points, worst geodetic error %.3g m, worst map error %.3g m\n", points, worst_geo_m,
              worst_map_m);
  RecordProperty("worst_geodetic_error_m", std::to_string(worst_geo_m));
  RecordProperty("worst_map_error_m", std::to_string(worst_map_m));
}

TEST(MapProjectorRoundTrip, UtmFramesHoldFarFromTheOrigin) {
  // LocalCartesianUTM / MGRS / TM frames stay exact 100-300 km out (inside the valid zone).
  for (const auto& info :
       {LocalCartesianUtm(35.6762, 139.6503), Mgrs("54SUE"), TransverseMercator(35.6762, 139.6503)}) {
    const MapProjector p = MustCreate(info);
    for (const double d : {100e3, 300e3}) {
      for (const double azi_deg : {0.0, 90.0, 200.0, 300.0}) {
        const double a = azi_deg * std::numbers::pi / 180.0;
        const Geodetic g = Offset(35.6762, 139.6503, d * std::sin(a), d * std::cos(a), 120.0);
        const Vec3 v = MustForward(p, g.lat_deg, g.lon_deg, g.height_m);
        auto back = p.Reverse(v);
        ASSERT_TRUE(back.ok()) << p.Describe() << ": " << back.status().ToString();
        EXPECT_LT(GeodeticDistanceM(g, *back), kRoundTripTolM) << p.Describe() << " d " << d << " azi " << azi_deg;
      }
    }
  }
}

TEST(MapProjectorRoundTrip, ConcurrentCallsGiveTheSerialResults) {
  const MapProjector p = MustCreate(LocalCartesianUtm(35.6762, 139.6503, 10.0));
  std::vector<Geodetic> pts;
  for (int i = 0; i < 400; ++i)
    pts.push_back(Offset(35.6762, 139.6503, (i % 20 - 10) * 900.0, (i / 20 - 10) * 900.0, i));
  std::vector<Vec3> serial;
  for (const auto& g : pts) serial.push_back(MustForward(p, g.lat_deg, g.lon_deg, g.height_m));
  std::vector<int> mismatches(4, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (int rep = 0; rep < 20; ++rep) {
        for (size_t i = 0; i < pts.size(); ++i) {
          auto v = p.Forward(pts[i]);
          auto g = v.ok() ? p.Reverse(*v) : Result<Geodetic>(v.status());
          if (!v.ok() || *v != serial[i] || !g.ok()) ++mismatches[t];
        }
      }
    });
  }
  for (auto& th : threads) th.join();
  for (int t = 0; t < 4; ++t) EXPECT_EQ(mismatches[t], 0) << "thread " << t;
}

// ---------------------------------------------------------------------------------------------
// Convergence, scale and ENU rotation

TEST(MapProjectorGrid, ConvergenceMatchesTheMappedNorthDirection) {
  for (const Site& s : kSites) {
    for (const ProjectorInfo& info : AllTypesAt(s)) {
      const MapProjector p = MustCreate(info);
      const Geodetic g = Offset(s.lat, s.lon, 8e3, 6e3, 0.0);
      auto gamma = p.GridConvergenceRad(g.lat_deg, g.lon_deg);
      ASSERT_TRUE(gamma.ok()) << gamma.status().ToString();
      // Map direction of a 1 m step north and east, by finite differences.
      const Geodetic n = Offset(g.lat_deg, g.lon_deg, 0.0, 1.0, 0.0);
      const Geodetic e = Offset(g.lat_deg, g.lon_deg, 1.0, 0.0, 0.0);
      const Vec3 v0 = MustForward(p, g.lat_deg, g.lon_deg, 0.0);
      const Vec3 dn = MustForward(p, n.lat_deg, n.lon_deg, 0.0) - v0;
      const Vec3 de = MustForward(p, e.lat_deg, e.lon_deg, 0.0) - v0;
      // map yaw = ENU yaw + γ: north (ENU yaw 90°) and east (0°).
      EXPECT_NEAR(std::remainder(std::atan2(dn.y(), dn.x()) - (std::numbers::pi / 2 + *gamma), 2 * std::numbers::pi),
                  0.0, 2e-6)
          << s.name << " " << p.Describe();
      EXPECT_NEAR(std::remainder(std::atan2(de.y(), de.x()) - *gamma, 2 * std::numbers::pi), 0.0, 2e-6)
          << s.name << " " << p.Describe();
      // Rotation: orthonormal, and maps ENU north onto the same map direction.
      auto r = p.RotationMapFromEnu(g.lat_deg, g.lon_deg);
      ASSERT_TRUE(r.ok());
      EXPECT_LT((r->transpose() * *r - Mat3::Identity()).norm(), 1e-12);
      EXPECT_NEAR(r->determinant(), 1.0, 1e-12);
      const Vec3 north_map = *r * Vec3::UnitY();
      EXPECT_NEAR(std::atan2(north_map.y(), north_map.x()), std::atan2(dn.y(), dn.x()), 2e-6) << p.Describe();
      // Scale: map distance over ellipsoid distance.
      auto k = p.GridScale(g.lat_deg, g.lon_deg);
      ASSERT_TRUE(k.ok());
      if (info.projector_type != ProjectorType::kLocalCartesian) {
        EXPECT_NEAR(std::hypot(de.x(), de.y()), *k, 1e-6) << p.Describe();
      } else {
        EXPECT_EQ(*k, 1.0);
      }
    }
  }
}

TEST(MapProjectorGrid, ConvergenceVanishesOnTheReferenceMeridian) {
  auto lc = MustCreate(LocalCartesian(35.0, 139.0)).GridConvergenceRad(35.0, 139.0);
  auto tm = MustCreate(TransverseMercator(35.0, 139.0)).GridConvergenceRad(35.3, 139.0);
  auto utm = MustCreate(LocalCartesianUtm(35.0, 140.0)).GridConvergenceRad(35.3, 141.0);  // zone 54's CM
  ASSERT_TRUE(lc.ok() && tm.ok() && utm.ok());
  EXPECT_NEAR(*lc, 0.0, 1e-15);
  EXPECT_NEAR(*tm, 0.0, 1e-15);
  EXPECT_NEAR(*utm, 0.0, 1e-15);
  auto k = MustCreate(LocalCartesianUtm(35.0, 140.0)).GridScale(35.3, 141.0);
  ASSERT_TRUE(k.ok());
  EXPECT_NEAR(*k, 0.9996, 1e-12);
  // East of the central meridian in the north, grid north is east of true north: γ > 0.
  auto east = MustCreate(LocalCartesianUtm(35.0, 140.0)).GridConvergenceRad(35.3, 142.5);
  ASSERT_TRUE(east.ok());
  EXPECT_GT(*east, 0.0);
}

TEST(MapProjectorGrid, LocalCartesianRotationMapsUpToTheHeightDirection) {
  const MapProjector p = MustCreate(LocalCartesian(35.6762, 139.6503));
  const Geodetic g = Offset(35.6762, 139.6503, -9e3, 7e3, 50.0);
  auto r = p.RotationMapFromEnu(g.lat_deg, g.lon_deg);
  ASSERT_TRUE(r.ok());
  const Vec3 up = MustForward(p, g.lat_deg, g.lon_deg, 51.0) - MustForward(p, g.lat_deg, g.lon_deg, 50.0);
  EXPECT_LT((*r * Vec3::UnitZ() - up).norm(), 1e-6);
}

// ---------------------------------------------------------------------------------------------
// Validation

TEST(MapProjectorValidation, ForwardRejectsBadGeodeticInput) {
  for (const auto& info :
       {LocalCartesian(35.0, 139.0), LocalCartesianUtm(35.0, 139.0), Mgrs("54SUE"), TransverseMercator(35.0, 139.0)}) {
    const MapProjector p = MustCreate(info);
    ExpectError(p.Forward(kNaN, 139.0, 0.0).status(), StatusCode::kInvalidArgument, "latitude_deg");
    ExpectError(p.Forward(35.0, kInf, 0.0).status(), StatusCode::kInvalidArgument, "longitude_deg");
    ExpectError(p.Forward(35.0, 139.0, kNaN).status(), StatusCode::kInvalidArgument, "height_m");
    ExpectError(p.Forward(90.5, 139.0, 0.0).status(), StatusCode::kInvalidArgument, "latitude_deg 90.5");
    ExpectError(p.Forward(-91.0, 139.0, 0.0).status(), StatusCode::kInvalidArgument, "latitude_deg");
    ExpectError(p.Forward(35.0, 180.5, 0.0).status(), StatusCode::kInvalidArgument, "longitude_deg 180.5");
    ExpectError(p.Forward(35.0, -181.0, 0.0).status(), StatusCode::kInvalidArgument, "longitude_deg");
    ExpectError(p.GridConvergenceRad(kNaN, 0.0).status(), StatusCode::kInvalidArgument, "latitude_deg");
    ExpectError(p.GridScale(0.0, kNaN).status(), StatusCode::kInvalidArgument, "longitude_deg");
    ExpectError(p.RotationMapFromEnu(95.0, 0.0).status(), StatusCode::kInvalidArgument, "latitude_deg");
    ExpectError(p.Reverse(Vec3(kNaN, 0, 0)).status(), StatusCode::kInvalidArgument, "map_xyz.x");
    ExpectError(p.Reverse(Vec3(0, kInf, 0)).status(), StatusCode::kInvalidArgument, "map_xyz.y");
    ExpectError(p.Reverse(Vec3(0, 0, -kInf)).status(), StatusCode::kInvalidArgument, "map_xyz.z");
  }
}

TEST(MapProjectorValidation, PointsOutsideTheValidZoneAreRefused) {
  // UTM zone 54 (central meridian 141E): 150E at 35N is ~820 km east of it (easting > 1000 km).
  const MapProjector utm = MustCreate(LocalCartesianUtm(35.6762, 139.6503));
  ExpectError(utm.Forward(35.0, 150.0, 0.0).status(), StatusCode::kInvalidArgument, "UTM zone 54N");
  ExpectError(utm.Forward(35.0, -60.0, 0.0).status(), StatusCode::kInvalidArgument, "latitude_deg/longitude_deg");
  ExpectError(utm.Reverse(Vec3(800e3, 0, 0)).status(), StatusCode::kInvalidArgument, "map_xyz.x");
  ExpectError(utm.Reverse(Vec3(0, 6e6, 0)).status(), StatusCode::kInvalidArgument, "map_xyz.y");
  ExpectError(utm.GridConvergenceRad(35.0, 150.0).status(), StatusCode::kInvalidArgument, "UTM zone 54N");
  const MapProjector mgrs = MustCreate(Mgrs("54SUE"));
  ExpectError(mgrs.Forward(35.0, 150.0, 0.0).status(), StatusCode::kInvalidArgument, "UTM zone 54N");
  ExpectError(mgrs.Reverse(Vec3(-400e3, 0, 0)).status(), StatusCode::kInvalidArgument, "map_xyz.x");

  const MapProjector tm = MustCreate(TransverseMercator(35.6762, 139.6503));
  ExpectError(tm.Forward(35.0, 139.6503 - 61.0, 0.0).status(), StatusCode::kInvalidArgument, "central meridian");
  ExpectError(tm.Forward(35.0, 139.6503 + 8.0, 0.0).status(), StatusCode::kInvalidArgument, "limit is 500 km");
  ExpectError(tm.Reverse(Vec3(600e3, 0, 0)).status(), StatusCode::kInvalidArgument, "map_xyz.x");
  ExpectError(tm.Reverse(Vec3(0, 7e6, 0)).status(), StatusCode::kInvalidArgument, "map_xyz.y");

  const MapProjector lc = MustCreate(LocalCartesian(35.6762, 139.6503));
  ExpectError(lc.Forward(45.0, 139.6503, 0.0).status(), StatusCode::kInvalidArgument, "LocalCartesian origin");
  ExpectError(lc.Forward(-35.6762, -40.3497, 0.0).status(), StatusCode::kInvalidArgument, "LocalCartesian origin");
  ExpectError(lc.Reverse(Vec3(0, 600e3, 0)).status(), StatusCode::kInvalidArgument, "map_xyz");
}

TEST(MapProjectorValidation, CreateRejectsBadProjectorInfo) {
  ExpectError(MapProjector::Create(LocalCartesian(95.0, 0.0)).status(), StatusCode::kInvalidArgument,
              "map_origin.latitude");
  ExpectError(MapProjector::Create(LocalCartesianUtm(35.0, kNaN)).status(), StatusCode::kInvalidArgument,
              "map_origin.longitude");
  ExpectError(MapProjector::Create(TransverseMercator(35.0, 200.0)).status(), StatusCode::kInvalidArgument,
              "map_origin.longitude");
  ExpectError(MapProjector::Create(LocalCartesian(35.0, 139.0, kInf)).status(), StatusCode::kInvalidArgument,
              "map_origin.altitude");
  ExpectError(MapProjector::Create(LocalCartesianUtm(85.0, 10.0)).status(), StatusCode::kInvalidArgument,
              "UTM coverage");
  for (const char* bad : {"", "54S", "54SUE12", "ZAB", "54SZZ", "54-UE", "99XAA"}) {
    ExpectError(MapProjector::Create(Mgrs(bad)).status(), StatusCode::kInvalidArgument, "mgrs_grid");
  }
  for (const double k : {0.0, -0.9996, kNaN, kInf}) {
    ExpectError(MapProjector::Create(TransverseMercator(35.0, 139.0, k)).status(), StatusCode::kInvalidArgument,
                "scale_factor");
  }
  ProjectorInfo local;
  local.projector_type = ProjectorType::kLocal;
  ExpectError(MapProjector::Create(local).status(), StatusCode::kFailedPrecondition, "no geo-reference");
}

TEST(MapProjectorValidation, Egm2008WithoutAGeoidFailsClearly) {
  for (ProjectorInfo info :
       {LocalCartesian(35.0, 139.0), LocalCartesianUtm(35.0, 139.0), Mgrs("54SUE"), TransverseMercator(35.0, 139.0)}) {
    info.vertical_datum = VerticalDatum::kEgm2008;
    const Status s = MapProjector::Create(info).status();
    ExpectError(s, StatusCode::kFailedPrecondition, "EGM2008 needs a geoid model");
    ExpectError(s, StatusCode::kFailedPrecondition, "geographiclib-get-geoids");
  }
}

TEST(ProjectorInfo, NamesRoundTripAndBadNamesListTheValidOnes) {
  for (const auto t : {ProjectorType::kLocal, ProjectorType::kLocalCartesian, ProjectorType::kLocalCartesianUtm,
                       ProjectorType::kMgrs, ProjectorType::kTransverseMercator}) {
    auto back = ParseProjectorType(ProjectorTypeName(t));
    ASSERT_TRUE(back.ok());
    EXPECT_EQ(*back, t);
  }
  EXPECT_EQ(ProjectorTypeName(ProjectorType::kLocalCartesianUtm), "LocalCartesianUTM");
  ExpectError(ParseProjectorType("UTM").status(), StatusCode::kInvalidArgument, "LocalCartesianUTM, MGRS");
  ExpectError(ParseProjectorType("mgrs").status(), StatusCode::kInvalidArgument, "projector_type 'mgrs'");
  ASSERT_TRUE(ParseVerticalDatum("EGM2008").ok());
  EXPECT_EQ(*ParseVerticalDatum("WGS84"), VerticalDatum::kWgs84);
  ExpectError(ParseVerticalDatum("EGM96").status(), StatusCode::kInvalidArgument, "WGS84, EGM2008");
  // Autoware's map_projection_loader: TM keeps its value, UTM-based types use 0.9996, local ones 1.0.
  EXPECT_EQ(EffectiveScaleFactor(TransverseMercator(0, 0, 1.25)), 1.25);
  ProjectorInfo utm = LocalCartesianUtm(0, 0);
  utm.scale_factor = 3.0;
  EXPECT_EQ(EffectiveScaleFactor(utm), 0.9996);
  EXPECT_EQ(EffectiveScaleFactor(Mgrs("54SUE")), 0.9996);
  EXPECT_EQ(EffectiveScaleFactor(LocalCartesian(0, 0)), 1.0);
}

}  // namespace
}  // namespace hdmap::core
