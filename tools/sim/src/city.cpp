// Procedural street generation (city.hpp).
#include "hdmap/tools/sim/city.hpp"

#include <algorithm>
#include <cmath>

namespace hdmap::tools::sim {
namespace {

// Streams of the city RNG, one per category, so that tuning one category leaves the others alone.
enum Stream : uint64_t { kBuildings = 1, kFences, kPoles, kSigns, kTrees, kCars, kSlabs };

Vec2 Tangent(double psi) { return {std::cos(psi), std::sin(psi)}; }
Vec2 Normal(double psi) { return {-std::sin(psi), std::cos(psi)}; }

// Min ground height over a few points of a footprint (for box bottoms below the terrain).
double MinGround(const Ground& g, const std::vector<Vec2>& pts) {
  double m = 1e300;
  for (const auto& p : pts) m = std::min(m, g.Height(p.x(), p.y()));
  return m;
}

// Sorted arc lengths of placed sidewalk furniture per side (poles, signs, trees keep apart).
struct Furniture {
  std::vector<double> s[2];
  bool Free(int side, double s0, double clearance) const {
    for (double x : s[side > 0]) {
      if (std::abs(x - s0) < clearance) return false;
    }
    return true;
  }
  void Add(int side, double s0) { s[side > 0].push_back(s0); }
};

}  // namespace

std::vector<Primitive> PlaceOnGround(const std::vector<Primitive>& local, const Ground& ground, double x, double y,
                                     double yaw) {
  const double z = ground.Height(x, y);
  const double c = std::cos(yaw), s = std::sin(yaw);
  std::vector<Primitive> out;
  out.reserve(local.size());
  for (const auto& p : local) {
    const Vec3 w(x + c * p.center.x() - s * p.center.y(), y + s * p.center.x() + c * p.center.y(), z + p.center.z());
    switch (p.shape) {
      case Shape::kBox:
        out.push_back(MakeBox(w, p.half, yaw + p.yaw, p.material, p.reflectivity));
        break;
      case Shape::kEllipsoid:
        out.push_back(MakeEllipsoid(w, p.half, yaw + p.yaw, p.material, p.reflectivity));
        break;
      case Shape::kCylinder:
        out.push_back(
            MakeCylinder(w.x(), w.y(), w.z() - p.half.z(), w.z() + p.half.z(), p.half.x(), p.material, p.reflectivity));
        break;
    }
  }
  return out;
}

std::vector<Primitive> CarShape(Rng& rng) {
  const double scale = rng.Uniform(0.92, 1.08);
  const float paint = static_cast<float>(rng.Uniform(0.15, 0.8));
  const double hl = 2.25 * scale, hw = 0.9 * std::min(1.0, scale);
  std::vector<Primitive> p;
  p.push_back(MakeBox(Vec3(0, 0, 0.65), Vec3(hl, hw, 0.35), 0, Material::kCarPaint, paint));  // body
  p.push_back(MakeBox(Vec3(-0.2 * scale, 0, 1.27), Vec3(1.2 * scale, hw - 0.1, 0.27), 0, Material::kCarPaint,
                      paint * 0.5f));  // cabin (glass)
  for (int i = 0; i < 4; ++i) {        // wheels
    const double wx = (i & 1 ? 1 : -1) * (hl - 0.85), wy = (i & 2 ? 1 : -1) * (hw - 0.12);
    p.push_back(MakeBox(Vec3(wx, wy, 0.33), Vec3(0.33, 0.11, 0.33), 0, Material::kCarPaint, 0.05f));
  }
  return p;
}

WorldObject MakeParkedCar(uint32_t id, const Route& route, const Ground& ground, const RoadLayout& road, double s,
                          int side, Rng& rng) {
  const double d = side * (road.lane_width_m + road.bike_lane_width_m + 0.5 * road.parking_width_m);
  const Vec2 xy = route.ToWorld(s, d);
  const double yaw = route.Heading(s) + (side > 0 ? M_PI : 0.0) + rng.Uniform(-0.03, 0.03);
  WorldObject o;
  o.id = id;
  o.kind = ObjectKind::kParkedCar;
  o.s = s;
  o.d = d;
  o.yaw = yaw;
  o.primitives = PlaceOnGround(CarShape(rng), ground, xy.x(), xy.y(), yaw);
  return o;
}

WorldObject MakeBarrier(uint32_t id, const Route& route, const Ground& ground, const RoadLayout& road, double s0,
                        int side, int elements, Rng& rng) {
  WorldObject o;
  o.id = id;
  o.kind = ObjectKind::kBarrier;
  const double d = side * (road.lane_width_m + road.bike_lane_width_m + 0.55 * road.parking_width_m);
  const double element = 2.0, gap = 0.25;
  const double length = elements * element + (elements - 1) * gap;
  o.s = s0 + 0.5 * length;
  o.d = d;
  o.yaw = route.Heading(o.s);
  const float refl = static_cast<float>(rng.Uniform(0.7, 0.9));
  for (int i = 0; i < elements; ++i) {
    const double sc = s0 + i * (element + gap) + 0.5 * element;
    const Vec2 xy = route.ToWorld(sc, d);
    const double z = ground.Height(xy.x(), xy.y());
    const double yaw = route.Heading(sc);
    // A block 2.0 x 0.45 x 1.0 m (its base 0.1 m into the terrain) and a 0.3 m warning board on top.
    o.primitives.push_back(
        MakeBox(Vec3(xy.x(), xy.y(), z + 0.45), Vec3(0.5 * element, 0.225, 0.55), yaw, Material::kBarrier, refl));
    o.primitives.push_back(
        MakeBox(Vec3(xy.x(), xy.y(), z + 1.25), Vec3(0.5 * element - 0.1, 0.03, 0.15), yaw, Material::kBarrier, 0.9f));
  }
  return o;
}

Primitive BuildingBox(const Route& route, const Ground& ground, const BuildingSite& site, double x0, double x1,
                      double y0, double y1, double z1, float reflectivity) {
  const double psi = site.yaw;
  const Vec2 f = route.ToWorld(site.s_center, site.side * site.front_d);
  const Vec2 ex = Tangent(psi), ey = site.side * Normal(psi);
  const double z_front = ground.Height(f.x(), f.y());
  std::vector<Vec2> corners;
  for (double x : {x0, x1}) {
    for (double y : {y0, y1}) corners.push_back(f + x * ex + y * ey);
  }
  const double z0 = MinGround(ground, corners) - 1.0;
  const double top = z_front + z1;
  const Vec2 c = f + 0.5 * (x0 + x1) * ex + 0.5 * (y0 + y1) * ey;
  return MakeBox(Vec3(c.x(), c.y(), 0.5 * (z0 + top)), Vec3(0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * (top - z0)), psi,
                 Material::kFacade, reflectivity);
}

CityLayout GenerateCity(const CityConfig& cfg, const Route& route, const Ground& ground, uint64_t seed) {
  CityLayout city;
  const RoadLayout& road = cfg.road;
  const double s_lo = route.s_begin(), s_hi = route.s_end();
  auto next_id = [&] { return city.next_id++; };

  // Sidewalk slabs: 2 m segments whose outer length covers the curve's outer edge (no gaps).
  {
    Rng rng(seed, kSlabs);
    const double seg = 2.0;
    const double d_mid = road.asphalt_edge() + 0.5 * road.sidewalk_width_m;
    for (int side : {-1, 1}) {
      for (double s = s_lo; s < s_hi; s += seg) {
        const double sc = s + 0.5 * seg;
        const double psi = route.Heading(sc);
        const double kappa = std::abs(route.Curvature(sc));
        const Vec2 c = route.ToWorld(sc, side * d_mid);
        const double half_len = 0.5 * seg * (1.0 + kappa * road.sidewalk_outer()) + 0.02;
        const double top = ground.Height(c.x(), c.y()) + road.curb_height_m;
        const double bottom = top - road.curb_height_m - 0.6;
        WorldObject o;
        o.id = next_id();
        o.kind = ObjectKind::kSidewalk;
        o.s = sc;
        o.d = side * d_mid;
        o.yaw = psi;
        o.primitives.push_back(MakeBox(Vec3(c.x(), c.y(), 0.5 * (top + bottom)),
                                       Vec3(half_len, 0.5 * road.sidewalk_width_m, 0.5 * (top - bottom)), psi,
                                       Material::kConcrete, static_cast<float>(rng.Uniform(0.28, 0.34))));
        city.objects.push_back(std::move(o));
      }
    }
  }

  // Buildings with recessed facades, and fences across wide gaps.
  {
    Rng rng(seed, kBuildings);
    Rng fence_rng(seed, kFences);
    const double min_front = road.sidewalk_outer() + 0.3;
    for (int side : {-1, 1}) {
      double cursor = s_lo + rng.Uniform(0.0, 8.0);
      std::vector<size_t> side_sites;
      while (cursor < s_hi) {
        BuildingSite site;
        site.side = side;
        site.frontage = rng.Uniform(cfg.building_frontage_min_m, cfg.building_frontage_max_m);
        site.depth = rng.Uniform(cfg.building_depth_min_m, cfg.building_depth_max_m);
        site.height = rng.Uniform(cfg.building_height_min_m, cfg.building_height_max_m);
        site.recess = rng.Uniform(cfg.recess_depth_min_m, cfg.recess_depth_max_m);
        site.s_center = cursor + 0.5 * site.frontage;
        site.yaw = route.Heading(site.s_center);
        site.front_d = min_front + rng.Uniform(0.0, cfg.building_setback_max_m);
        const double gap = rng.Uniform(cfg.building_gap_min_m, cfg.building_gap_max_m);
        const bool arcade = rng.Bernoulli(0.4);
        const float refl = static_cast<float>(rng.Uniform(0.3, 0.7));
        const int bays_hint = static_cast<int>(rng.UniformInt(0, 1000));
        // On a curve a straight facade comes closer to the street at one end: push it out.
        for (int iter = 0; iter < 4; ++iter) {
          const Vec2 f = route.ToWorld(site.s_center, side * site.front_d);
          double worst = 1e300;
          for (double x : {-0.5 * site.frontage, 0.5 * site.frontage}) {
            double s, d;
            route.Project(f + x * Tangent(site.yaw), &s, &d);
            worst = std::min(worst, side * d);
          }
          if (worst >= min_front - 1e-3) break;
          site.front_d += min_front - worst + 0.01;
        }
        cursor += site.frontage + gap;
        if (site.s_center + 0.5 * site.frontage > s_hi) break;

        WorldObject o;
        o.id = next_id();
        o.kind = ObjectKind::kBuilding;
        o.s = site.s_center;
        o.d = side * (site.front_d + 0.5 * site.depth);
        o.yaw = site.yaw;
        site.id = o.id;
        const double hw = 0.5 * site.frontage, r = site.recess, H = site.height;
        o.primitives.push_back(BuildingBox(route, ground, site, -hw, hw, r, site.depth, H, refl));  // body
        if (!arcade) {
          // Full-height bays separated by recesses; the end bays make solid corners.
          const double wr = 1.2 + 1.8 * ((bays_hint % 100) / 100.0);
          const double wb_target = 2.5 + 3.5 * ((bays_hint / 100) / 10.0);
          const int n = std::max(2, static_cast<int>(std::lround((site.frontage + wr) / (wb_target + wr))));
          const double wb = (site.frontage - (n - 1) * wr) / n;
          for (int i = 0; i < n; ++i) {
            const double x0 = -hw + i * (wb + wr);
            o.primitives.push_back(BuildingBox(route, ground, site, x0, x0 + wb, 0.0, r + 0.3, H, refl));
          }
        } else {
          // Ground-floor arcade: a flush upper facade over pillars, the recessed wall behind.
          const double h_arc = 3.5 + (bays_hint % 10) * 0.1;
          Primitive upper = BuildingBox(route, ground, site, -hw, hw, 0.0, r + 0.3, H, refl);
          // Lift the upper slab's bottom to the arcade height: rebuild it from its top down.
          const double top = upper.center.z() + upper.half.z();
          const Vec2 f = route.ToWorld(site.s_center, side * site.front_d);
          const double z_arc = ground.Height(f.x(), f.y()) + h_arc;
          upper.center.z() = 0.5 * (top + z_arc);
          upper.half.z() = 0.5 * (top - z_arc);
          o.primitives.push_back(upper);
          const int n = std::max(2, static_cast<int>(std::ceil(site.frontage / 4.5)) + 1);
          for (int i = 0; i < n; ++i) {
            const double xc = -hw + 0.3 + i * (site.frontage - 0.6) / (n - 1);
            o.primitives.push_back(
                BuildingBox(route, ground, site, xc - 0.3, xc + 0.3, 0.0, r + 0.3, h_arc + 0.2, refl * 0.9f));
          }
        }
        city.objects.push_back(std::move(o));
        side_sites.push_back(city.buildings.size());
        city.buildings.push_back(site);
      }
      // Gaps to the neighbours, and fences across the wide ones.
      for (size_t k = 0; k < side_sites.size(); ++k) {
        BuildingSite& b = city.buildings[side_sites[k]];
        const double b0 = b.s_center - 0.5 * b.frontage, b1 = b.s_center + 0.5 * b.frontage;
        if (k > 0) {
          const BuildingSite& p = city.buildings[side_sites[k - 1]];
          b.gap_before = b0 - (p.s_center + 0.5 * p.frontage);
        } else {
          b.gap_before = b0 - s_lo;
        }
        if (k + 1 < side_sites.size()) {
          const BuildingSite& n = city.buildings[side_sites[k + 1]];
          b.gap_after = (n.s_center - 0.5 * n.frontage) - b1;
          if (b.gap_after >= 6.0 && fence_rng.Bernoulli(cfg.fence_probability)) {
            const double d_line = side * (std::min(b.front_d, n.front_d) + 0.1);
            const Vec2 a = route.ToWorld(b1 + 0.2, d_line), c = route.ToWorld(b1 + b.gap_after - 0.2, d_line);
            const Vec2 mid = 0.5 * (a + c);
            const double len = (c - a).norm();
            const double yaw = std::atan2(c.y() - a.y(), c.x() - a.x());
            const double h = fence_rng.Uniform(1.2, 2.0);
            const double zg = MinGround(ground, {a, mid, c});
            WorldObject f;
            f.id = next_id();
            f.kind = ObjectKind::kFence;
            f.s = b1 + 0.5 * b.gap_after;
            f.d = d_line;
            f.yaw = yaw;
            const double ztop = ground.Height(mid.x(), mid.y()) + h;
            f.primitives.push_back(MakeBox(Vec3(mid.x(), mid.y(), 0.5 * (zg - 0.3 + ztop)),
                                           Vec3(0.5 * len, 0.025, 0.5 * (ztop - zg + 0.3)), yaw, Material::kFence,
                                           static_cast<float>(fence_rng.Uniform(0.3, 0.55))));
            const int posts = std::max(2, static_cast<int>(std::ceil(len / 2.5)) + 1);
            for (int i = 0; i < posts; ++i) {
              const Vec2 p = a + (c - a) * (static_cast<double>(i) / (posts - 1));
              const double zp = ground.Height(p.x(), p.y());
              f.primitives.push_back(MakeCylinder(p.x(), p.y(), zp - 0.3, zp + h + 0.1, 0.04, Material::kMetal, 0.45f));
            }
            city.objects.push_back(std::move(f));
          }
        } else {
          b.gap_after = s_hi - b1;
        }
      }
    }
  }

  // Sidewalk furniture: street lights, signs, trees (kept >= 2.5 m apart along each side).
  Furniture furniture;
  {
    Rng rng(seed, kPoles);
    for (int side : {-1, 1}) {
      for (double s = s_lo + rng.Uniform(0.0, cfg.pole_spacing_m); s < s_hi;
           s += cfg.pole_spacing_m * rng.Uniform(0.8, 1.2)) {
        const double d = side * (road.asphalt_edge() + 0.45);
        const Vec2 xy = route.ToWorld(s, d);
        const double psi = route.Heading(s);
        const double z = ground.Height(xy.x(), xy.y());
        const double h = rng.Uniform(7.0, 10.0);
        const double radius = rng.Uniform(0.15, 0.19);
        WorldObject o;
        o.id = next_id();
        o.kind = ObjectKind::kPole;
        o.s = s;
        o.d = d;
        o.yaw = psi;
        o.primitives.push_back(MakeCylinder(xy.x(), xy.y(), z - 0.5, z + h, radius, Material::kMetal, 0.45f));
        const Vec2 arm = route.ToWorld(s, d - side * 1.0);  // toward the road
        o.primitives.push_back(
            MakeBox(Vec3(arm.x(), arm.y(), z + h - 0.3), Vec3(0.06, 1.0, 0.05), psi, Material::kMetal, 0.45f));
        const Vec2 head = route.ToWorld(s, d - side * 2.0);
        o.primitives.push_back(
            MakeBox(Vec3(head.x(), head.y(), z + h - 0.4), Vec3(0.2, 0.3, 0.08), psi, Material::kMetal, 0.6f));
        furniture.Add(side, s);
        city.objects.push_back(std::move(o));
      }
    }
  }
  {
    Rng rng(seed, kSigns);
    for (int side : {-1, 1}) {
      for (double s = s_lo + rng.Uniform(0.0, cfg.sign_spacing_m); s < s_hi;
           s += cfg.sign_spacing_m * rng.Uniform(0.7, 1.3)) {
        double sp = s;
        for (int k = 0; k < 4 && !furniture.Free(side, sp, 2.5); ++k) sp += 3.0;
        if (!furniture.Free(side, sp, 2.5)) continue;
        const double d = side * (road.asphalt_edge() + 0.35);
        const Vec2 xy = route.ToWorld(sp, d);
        const double psi = route.Heading(sp);
        const double z = ground.Height(xy.x(), xy.y());
        const double h = rng.Uniform(2.6, 3.2);
        const double plate = rng.Uniform(0.3, 0.42);  // half size
        WorldObject o;
        o.id = next_id();
        o.kind = ObjectKind::kSign;
        o.s = sp;
        o.d = d;
        o.yaw = psi;
        o.primitives.push_back(MakeCylinder(xy.x(), xy.y(), z - 0.3, z + h, 0.045, Material::kMetal, 0.45f));
        // The plate faces the traffic of its side: in front of the post against the driving direction.
        const Vec2 pc = xy + (side < 0 ? -0.07 : 0.07) * Tangent(psi);
        o.primitives.push_back(MakeBox(Vec3(pc.x(), pc.y(), z + h - plate), Vec3(0.02, plate, plate), psi,
                                       Material::kSign, static_cast<float>(rng.Uniform(0.8, 0.95))));
        furniture.Add(side, sp);
        city.objects.push_back(std::move(o));
      }
    }
  }
  {
    Rng rng(seed, kTrees);
    for (int side : {-1, 1}) {
      for (double s = s_lo + rng.Uniform(0.0, cfg.tree_spacing_m); s < s_hi;
           s += cfg.tree_spacing_m * rng.Uniform(0.7, 1.3)) {
        const double trunk_r = rng.Uniform(0.12, 0.22), trunk_h = rng.Uniform(2.3, 3.2);
        const double crown = rng.Uniform(1.5, 2.5);
        const int blobs = static_cast<int>(rng.UniformInt(6, 9));
        const float leaf = static_cast<float>(rng.Uniform(0.25, 0.4));
        if (!furniture.Free(side, s, 2.5)) continue;
        const double d = side * (road.asphalt_edge() + 1.3);
        const Vec2 xy = route.ToWorld(s, d);
        const double z = ground.Height(xy.x(), xy.y());
        WorldObject o;
        o.id = next_id();
        o.kind = ObjectKind::kTree;
        o.s = s;
        o.d = d;
        o.yaw = route.Heading(s);
        o.primitives.push_back(
            MakeCylinder(xy.x(), xy.y(), z - 0.3, z + trunk_h + 0.5 * crown, trunk_r, Material::kBark, 0.2f));
        const Vec3 c(xy.x(), xy.y(), z + trunk_h + 0.75 * crown);
        for (int i = 0; i < blobs; ++i) {
          const Vec3 off(rng.Uniform(-0.45, 0.45) * crown, rng.Uniform(-0.45, 0.45) * crown,
                         rng.Uniform(-0.3, 0.35) * crown);
          const Vec3 axes(rng.Uniform(0.5, 0.75) * crown, rng.Uniform(0.5, 0.75) * crown,
                          rng.Uniform(0.45, 0.7) * crown);
          o.primitives.push_back(MakeEllipsoid(c + off, axes, rng.Uniform(0, M_PI), Material::kFoliage,
                                               leaf + static_cast<float>(rng.Uniform(-0.04, 0.04))));
        }
        furniture.Add(side, s);
        city.objects.push_back(std::move(o));
      }
    }
  }

  // Parking: slots along both parking lanes; no-parking stretches of 3-5 slots stay empty.
  {
    Rng rng(seed, kCars);
    for (int side : {-1, 1}) {
      int no_parking_left = 0;
      for (double s = s_lo + 0.5 * cfg.parking_slot_m; s + 0.5 * cfg.parking_slot_m < s_hi; s += cfg.parking_slot_m) {
        if (no_parking_left == 0 && rng.Bernoulli(0.08)) no_parking_left = static_cast<int>(rng.UniformInt(3, 5));
        ParkingSlot slot{s, side, kNoObject};
        const bool park = no_parking_left == 0 && rng.Bernoulli(cfg.parked_car_probability);
        if (no_parking_left > 0) --no_parking_left;
        if (park) {
          const double jitter = rng.Uniform(-0.4, 0.4);
          WorldObject car = MakeParkedCar(next_id(), route, ground, road, s + jitter, side, rng);
          slot.car_id = car.id;
          city.objects.push_back(std::move(car));
        }
        city.slots.push_back(slot);
      }
    }
  }
  return city;
}

}  // namespace hdmap::tools::sim
