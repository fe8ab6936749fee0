// Simulator geometry: primitive ray tests against analytic ranges, the terrain, and the world's
// grid-accelerated ray caster against brute force.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <memory>

#include "hdmap/tools/sim/changes.hpp"
#include "hdmap/tools/sim/city.hpp"
#include "hdmap/tools/sim/world.hpp"

namespace hdmap::tools::sim {
namespace {

constexpr double kTol = 1e-9;

GroundConfig FlatGround(double z = 0.0) {
  GroundConfig g;
  g.base_height_m = z;
  g.slope_x = g.slope_y = 0.0;
  g.undulation_amplitude_m = 0.0;
  return g;
}

TEST(Primitive, RayHitsAWallAtItsDistance) {
  // A wall whose near face is the plane x = 9.5.
  const Primitive wall = MakeBox(Vec3(10, 0, 2), Vec3(0.5, 5, 2), 0.0, Material::kFacade, 0.5f);
  double t;
  Vec3 n;
  ASSERT_TRUE(Intersect(wall, Vec3(0, 0, 1), Vec3(1, 0, 0), 0, 100, &t, &n));
  EXPECT_NEAR(t, 9.5, kTol);
  EXPECT_NEAR((n - Vec3(-1, 0, 0)).norm(), 0, kTol);
  // Oblique ray at 20 deg: range 9.5 / cos(20 deg).
  const double a = 20.0 * M_PI / 180.0;
  ASSERT_TRUE(Intersect(wall, Vec3(0, 0, 1), Vec3(std::cos(a), std::sin(a), 0), 0, 100, &t, &n));
  EXPECT_NEAR(t, 9.5 / std::cos(a), kTol);
  // Beyond t_max, pointing away, above it, or starting inside: no hit.
  EXPECT_FALSE(Intersect(wall, Vec3(0, 0, 1), Vec3(1, 0, 0), 0, 9.0, &t, &n));
  EXPECT_FALSE(Intersect(wall, Vec3(0, 0, 1), Vec3(-1, 0, 0), 0, 100, &t, &n));
  EXPECT_FALSE(Intersect(wall, Vec3(0, 0, 4.5), Vec3(1, 0, 0), 0, 100, &t, &n));
  EXPECT_FALSE(Intersect(wall, Vec3(10, 0, 2), Vec3(1, 0, 0), 0, 100, &t, &n));
}

TEST(Primitive, RotatedBoxCylinderAndEllipsoidRanges) {
  // Box turned by 90 deg: its local x half extent (3) now spans y.
  const Primitive box = MakeBox(Vec3(0, 10, 0), Vec3(3, 0.5, 1), M_PI / 2, Material::kFacade, 0.5f);
  double t;
  Vec3 n;
  ASSERT_TRUE(Intersect(box, Vec3(0, 0, 0), Vec3(0, 1, 0), 0, 100, &t, &n));
  EXPECT_NEAR(t, 7.0, 1e-9);
  EXPECT_NEAR((n - Vec3(0, -1, 0)).norm(), 0, 1e-9);

  const Primitive pole = MakeCylinder(20, 0, 0, 8, 0.2, Material::kMetal, 0.5f);
  ASSERT_TRUE(Intersect(pole, Vec3(0, 0, 1.5), Vec3(1, 0, 0), 0, 100, &t, &n));
  EXPECT_NEAR(t, 19.8, 1e-9);
  ASSERT_TRUE(Intersect(pole, Vec3(20, 0, 10), Vec3(0, 0, -1), 0, 100, &t, &n));  // top cap
  EXPECT_NEAR(t, 2.0, 1e-9);
  EXPECT_NEAR(n.z(), 1.0, 1e-12);
  EXPECT_FALSE(Intersect(pole, Vec3(0, 0, 9), Vec3(1, 0, 0), 0, 100, &t, &n));  // over it

  const Primitive crown = MakeEllipsoid(Vec3(0, 0, 5), Vec3(2, 1, 3), 0.0, Material::kFoliage, 0.3f);
  ASSERT_TRUE(Intersect(crown, Vec3(-10, 0, 5), Vec3(1, 0, 0), 0, 100, &t, &n));
  EXPECT_NEAR(t, 8.0, 1e-9);
  ASSERT_TRUE(Intersect(crown, Vec3(0, 0, 20), Vec3(0, 0, -1), 0, 100, &t, &n));
  EXPECT_NEAR(t, 12.0, 1e-9);
}

TEST(Primitive, SurfaceSamplesLieOnTheSurface) {
  const std::vector<Primitive> prims = {MakeBox(Vec3(1, 2, 3), Vec3(2, 1, 0.5), 0.7, Material::kFacade, 0.5f),
                                        MakeCylinder(0, 0, -1, 4, 0.3, Material::kMetal, 0.5f),
                                        MakeEllipsoid(Vec3(0, 0, 5), Vec3(2, 1.5, 1), 0.3, Material::kFoliage, 0.5f)};
  for (const auto& p : prims) {
    std::vector<Vec3> pts;
    SampleSurface(p, 0.1, &pts);
    ASSERT_GT(pts.size(), 100u);
    for (const auto& x : pts) {
      EXPECT_TRUE(Inside(p, x, -1e-6));  // within the solid dilated by 1 um
      EXPECT_FALSE(Inside(p, x, 1e-6));  // not strictly inside
    }
  }
}

TEST(Ground, FlatAndSlopedTerrainRanges) {
  const Ground flat(FlatGround(0.0), 1);
  double t;
  const double el = 10.0 * M_PI / 180.0;
  ASSERT_TRUE(flat.Intersect(Vec3(0, 0, 2), Vec3(std::cos(el), 0, -std::sin(el)), 200, &t));
  EXPECT_NEAR(t, 2.0 / std::sin(el), 1e-6);
  EXPECT_FALSE(flat.Intersect(Vec3(0, 0, 2), Vec3(1, 0, 0), 200, &t));    // horizontal
  EXPECT_FALSE(flat.Intersect(Vec3(0, 0, -1), Vec3(0, 0, -1), 200, &t));  // from below

  GroundConfig cfg;  // default: sloped and undulating
  const Ground g(cfg, 7);
  int hits = 0;
  for (int i = 0; i < 2000; ++i) {
    const double az = 0.0314 * i, e = -0.004 - 0.0004 * i;  // from grazing to steep
    const Vec3 o(3.0 * std::cos(i), 5.0 * std::sin(i), g.Height(3.0 * std::cos(i), 5.0 * std::sin(i)) + 1.8);
    const Vec3 d(std::cos(e) * std::cos(az), std::cos(e) * std::sin(az), std::sin(e));
    Vec3 n;
    if (!g.Intersect(o, d, 300, &t, &n)) continue;
    ++hits;
    const Vec3 p = o + t * d;
    EXPECT_NEAR(p.z(), g.Height(p.x(), p.y()), 1e-5);
    EXPECT_NEAR((n - g.Normal(p.x(), p.y())).norm(), 0.0, 1e-4);
    // No earlier crossing: the ray is above the terrain at every metre before the hit.
    for (double s = 0.5; s < t - 0.5; s += 0.5) {
      const Vec3 q = o + s * d;
      ASSERT_GT(q.z(), g.Height(q.x(), q.y()));
    }
  }
  EXPECT_GT(hits, 1500);
}

class CityWorld : public ::testing::Test {
 protected:
  CityWorld() : route_(RouteCfg(), 3), ground_(CityConfig{}.ground, 3) {
    city_ = GenerateCity(CityConfig{}, route_, ground_, 3);
    world_ = std::make_unique<World>(&route_, &ground_, RoadLayout{}, city_.objects, 4.0);
  }
  static RouteConfig RouteCfg() {
    RouteConfig r;
    r.length_m = 150;
    r.margin_m = 40;
    return r;
  }
  Route route_;
  Ground ground_;
  CityLayout city_;
  std::unique_ptr<World> world_;
};

TEST_F(CityWorld, GridCastMatchesBruteForce) {
  // Brute force: every primitive of every object, and the terrain.
  std::vector<Primitive> all;
  std::vector<uint32_t> ids;
  for (const auto& o : world_->objects()) {
    for (const auto& p : o.primitives) {
      all.push_back(p);
      ids.push_back(o.id);
    }
  }
  Rng rng(11, 1);
  int object_hits = 0, ground_hits = 0;
  for (int i = 0; i < 4000; ++i) {
    const double s = rng.Uniform(0, 150);
    const Vec2 xy = route_.ToWorld(s, rng.Uniform(-3.5, 3.5));
    const Vec3 o(xy.x(), xy.y(), ground_.Height(xy.x(), xy.y()) + rng.Uniform(1.0, 3.0));
    const double az = rng.Uniform(-M_PI, M_PI), el = rng.Uniform(-0.5, 0.3);
    const Vec3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    double best = 120.0;
    uint32_t best_id = kGroundObjectId;
    bool any = false;
    double tg;
    if (ground_.Intersect(o, d, 120.0, &tg)) best = tg, any = true;
    for (size_t k = 0; k < all.size(); ++k) {
      double t;
      Vec3 n;
      if (Intersect(all[k], o, d, 1e-6, best, &t, &n)) best = t, best_id = ids[k], any = true;
    }
    Hit hit;
    const bool got = world_->Cast(o, d, 120.0, &hit);
    ASSERT_EQ(got, any) << "ray " << i;
    if (!got) continue;
    ASSERT_NEAR(hit.range, best, 1e-6) << "ray " << i;
    ASSERT_EQ(hit.object_id, best_id) << "ray " << i;
    (best_id == kGroundObjectId ? ground_hits : object_hits)++;
  }
  EXPECT_GT(object_hits, 1000);
  EXPECT_GT(ground_hits, 1000);
}

TEST_F(CityWorld, LanesAreFreeAndTheCityHasEveryKind) {
  std::map<ObjectKind, int> kinds;
  for (const auto& o : world_->objects()) kinds[o.kind]++;
  for (ObjectKind k : {ObjectKind::kSidewalk, ObjectKind::kBuilding, ObjectKind::kPole, ObjectKind::kSign,
                       ObjectKind::kTree, ObjectKind::kParkedCar}) {
    EXPECT_GT(kinds[k], 0) << ObjectKindName(k);
  }
  // Driving and bike lanes are clear of every solid from 0.05 m to 4.5 m above the terrain.
  const RoadLayout road;
  const double edge = road.lane_width_m + road.bike_lane_width_m;
  for (double s = route_.s_begin(); s < route_.s_end(); s += 0.5) {
    for (double d = -edge + 0.05; d < edge; d += 0.25) {
      const Vec2 xy = route_.ToWorld(s, d);
      for (double h : {0.05, 1.0, 2.0, 4.5}) {
        ASSERT_FALSE(world_->InsideAny(Vec3(xy.x(), xy.y(), ground_.Height(xy.x(), xy.y()) + h), nullptr, 0.0))
            << "s " << s << " d " << d << " h " << h;
      }
    }
  }
}

TEST_F(CityWorld, TerrainMaterialFollowsTheRoadMarkings) {
  Material m;
  float r;
  const RoadLayout road;
  int markings = 0, asphalt = 0;
  for (double s = 0; s < 100; s += 0.25) {
    const Vec2 c = route_.ToWorld(s, 0.0);
    world_->TerrainSurface(c.x(), c.y(), &m, &r);
    markings += m == Material::kLaneMarking;
    asphalt += m == Material::kAsphalt;
    const Vec2 edge = route_.ToWorld(s, -road.lane_width_m);  // solid lane edge line
    world_->TerrainSurface(edge.x(), edge.y(), &m, &r);
    EXPECT_EQ(m, Material::kLaneMarking);
    EXPECT_GT(r, 0.6f);
  }
  // Dashed centre line: dash 3 m, gap 6 m.
  EXPECT_NEAR(static_cast<double>(markings) / (markings + asphalt), 1.0 / 3.0, 0.03);
  const Vec2 far = route_.ToWorld(50, 30);
  world_->TerrainSurface(far.x(), far.y(), &m, &r);
  EXPECT_EQ(m, Material::kTerrain);
}

TEST(Route, ProjectInvertsToWorld) {
  RouteConfig rc;
  rc.length_m = 800;
  const Route route(rc, 5);
  EXPECT_NEAR(route.Point(0).norm(), 0.0, 1e-9);
  Rng rng(5, 2);
  for (int i = 0; i < 500; ++i) {
    const double s = rng.Uniform(route.s_begin(), route.s_end()), d = rng.Uniform(-40, 40);
    double s2, d2, s3, d3;
    route.Project(route.ToWorld(s, d), &s2, &d2);
    EXPECT_NEAR(s2, s, 1e-6);
    EXPECT_NEAR(d2, d, 1e-6);
    // The polyline projection serves the road surface (|d| <= 8 m): cm in s, mm in d.
    const double dr = d / 5.0;
    route.ProjectPolyline(route.ToWorld(s, dr), &s3, &d3);
    EXPECT_NEAR(s3, s, 0.03);
    EXPECT_NEAR(d3, dr, 0.002);
  }
  // Arc length: the polyline of 0.1 m steps is as long as the parameter range.
  double len = 0;
  for (double s = 0; s < 800; s += 0.1) len += (route.Point(s + 0.1) - route.Point(s)).norm();
  EXPECT_NEAR(len, 800.0, 1e-3);
}

TEST(SolidVolume, BoxesAboveTheTerrain) {
  const Ground flat(FlatGround(0.0), 1);
  // A 2 x 2 x 4 m box with 1 m below the terrain: 2 x 2 x 3 = 12 m^3 above.
  const Primitive a = MakeBox(Vec3(0, 0, 1), Vec3(1, 1, 2), 0.0, Material::kFacade, 0.5f);
  EXPECT_NEAR(SolidVolume({a}, flat), 12.0, 1e-9);
  // A second 12 m^3 box overlapping it by 1 x 2 x 3 m: the union is 12 + 12 - 6 = 18 m^3.
  const Primitive b = MakeBox(Vec3(1, 0, 1.5), Vec3(1, 1, 1.5), 0.0, Material::kFacade, 0.5f);
  EXPECT_NEAR(SolidVolume({a, b}, flat), 18.0, 0.1);
}

}  // namespace
}  // namespace hdmap::tools::sim
