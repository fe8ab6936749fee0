// The `changed` scenario's edits of the base world (changes.hpp).
#include "hdmap/tools/sim/changes.hpp"

#include <algorithm>
#include <cmath>
#include <unordered_map>

namespace hdmap::tools::sim {
namespace {

constexpr uint64_t kChangeStream = 0xC4A96E;

// Above-ground volume of one primitive (the terrain is taken as flat at the primitive's centre).
double AboveGround(const Primitive& p, const Ground& g) {
  const double bottom = p.center.z() - p.half.z(), top = p.center.z() + p.half.z();
  const double zg = g.Height(p.center.x(), p.center.y());
  if (bottom >= zg) return Volume(p);
  if (top <= zg) return 0.0;
  switch (p.shape) {
    case Shape::kBox:
      return 4.0 * p.half.x() * p.half.y() * (top - zg);
    case Shape::kCylinder:
      return M_PI * p.half.x() * p.half.x() * (top - zg);
    case Shape::kEllipsoid: {
      const double c = p.half.z(), h = top - zg;
      return M_PI * p.half.x() * p.half.y() * h * h * (3 * c - h) / (3 * c * c);
    }
  }
  return 0.0;
}

// Lattice volume of {x in a and in b, above ground, accepted by `keep`} over the AABB intersection.
template <typename Keep>
double LatticeVolume(const Aabb& box, double step, const Ground& g, Keep&& keep) {
  if (box.Empty()) return 0.0;
  const Eigen::Vector3i lo = (box.min / step).array().floor().cast<int>();
  const Eigen::Vector3i hi = (box.max / step).array().ceil().cast<int>();
  size_t n = 0;
  for (int i = lo.x(); i < hi.x(); ++i) {
    for (int j = lo.y(); j < hi.y(); ++j) {
      const double x = (i + 0.5) * step, y = (j + 0.5) * step;
      const double zg = g.Height(x, y);
      for (int k = lo.z(); k < hi.z(); ++k) {
        const Vec3 p(x, y, (k + 0.5) * step);
        if (p.z() < zg || !box.Contains(p)) continue;
        if (keep(p)) ++n;
      }
    }
  }
  return static_cast<double>(n) * step * step * step;
}

Aabb Intersection(const Aabb& a, const Aabb& b) {
  Aabb r{a.min.cwiseMax(b.min), a.max.cwiseMin(b.max)};
  return r;
}

// Bounding box of an object's primitives with its bottom clipped to the terrain.
OrientedBox GroundClippedBox(const std::vector<Primitive>& prims, double yaw, const Ground& g) {
  OrientedBox b = BoundingBox(prims, yaw);
  const double c = std::cos(yaw), s = std::sin(yaw);
  double zg = 1e300;
  for (int i = 0; i < 4; ++i) {
    const double lx = (i & 1 ? 1 : -1) * b.half.x(), ly = (i & 2 ? 1 : -1) * b.half.y();
    zg = std::min(zg, g.Height(b.center.x() + c * lx - s * ly, b.center.y() + s * lx + c * ly));
  }
  zg = std::min(zg, g.Height(b.center.x(), b.center.y()));
  const double bottom = std::max(b.center.z() - b.half.z(), zg), top = b.center.z() + b.half.z();
  if (top > bottom) {
    b.center.z() = 0.5 * (top + bottom);
    b.half.z() = 0.5 * (top - bottom);
  }
  return b;
}

// Moves an object's primitives rigidly from pose (from, yaw_from) to (to, yaw_to) on the terrain.
std::vector<Primitive> MovePrimitives(const std::vector<Primitive>& prims, const Ground& g, const Vec2& from,
                                      double yaw_from, const Vec2& to, double yaw_to) {
  const double dz = g.Height(to.x(), to.y()) - g.Height(from.x(), from.y());
  const double dyaw = yaw_to - yaw_from;
  const double c = std::cos(dyaw), s = std::sin(dyaw);
  std::vector<Primitive> out;
  for (const auto& p : prims) {
    const Vec2 r = p.center.head<2>() - from;
    const Vec3 center(to.x() + c * r.x() - s * r.y(), to.y() + s * r.x() + c * r.y(), p.center.z() + dz);
    switch (p.shape) {
      case Shape::kBox:
        out.push_back(MakeBox(center, p.half, p.yaw + dyaw, p.material, p.reflectivity));
        break;
      case Shape::kEllipsoid:
        out.push_back(MakeEllipsoid(center, p.half, p.yaw + dyaw, p.material, p.reflectivity));
        break;
      case Shape::kCylinder:
        out.push_back(MakeCylinder(center.x(), center.y(), center.z() - p.half.z(), center.z() + p.half.z(), p.half.x(),
                                   p.material, p.reflectivity));
        break;
    }
  }
  return out;
}

template <typename T>
void Shuffle(std::vector<T>* v, Rng& rng) {
  for (size_t i = v->size(); i > 1; --i) std::swap((*v)[i - 1], (*v)[static_cast<size_t>(rng.UniformInt(0, i - 1))]);
}

// Arc-length intervals per side already taken by a change (kept 3 m apart).
struct Taken {
  struct Span {
    int side;
    double s0, s1;
  };
  std::vector<Span> spans;
  bool Free(int side, double s0, double s1) const {
    for (const auto& sp : spans) {
      if (sp.side == side && s0 < sp.s1 + 3.0 && sp.s0 - 3.0 < s1) return false;
    }
    return true;
  }
  void Add(int side, double s0, double s1) { spans.push_back({side, s0, s1}); }
};

int SideOf(double d) { return d > 0 ? 1 : -1; }

}  // namespace

std::string_view ChangeTypeName(ChangeType type) {
  switch (type) {
    case ChangeType::kAdded:
      return "added";
    case ChangeType::kRemoved:
      return "removed";
    case ChangeType::kMoved:
      return "moved";
    case ChangeType::kExtended:
      return "extended";
  }
  return "unknown";
}

double SolidVolume(const std::vector<Primitive>& prims, const Ground& ground) {
  // Sum of the parts, minus what overlapping parts count twice: a lattice point inside k > 1
  // primitives is counted once for each pair (first container, other container).
  constexpr double kStep = 0.1;
  double v = 0.0;
  for (const auto& p : prims) v += AboveGround(p, ground);
  for (size_t i = 0; i < prims.size(); ++i) {
    for (size_t j = i + 1; j < prims.size(); ++j) {
      const Aabb box = Intersection(Bounds(prims[i]), Bounds(prims[j]));
      v -= LatticeVolume(box, kStep, ground, [&](const Vec3& x) {
        if (!Inside(prims[i], x, 0.0) || !Inside(prims[j], x, 0.0)) return false;
        for (size_t k = 0; k < i; ++k) {
          if (Inside(prims[k], x, 0.0)) return false;
        }
        return true;
      });
    }
  }
  return std::max(0.0, v);
}

ChangedWorld GenerateChanges(const CityLayout& base, const ChangeConfig& cfg, const CityConfig& city_cfg,
                             const Route& route, const Ground& ground, uint64_t seed) {
  Rng rng(seed, kChangeStream);
  ChangedWorld out;
  std::unordered_map<uint32_t, size_t> index;
  for (size_t i = 0; i < base.objects.size(); ++i) index[base.objects[i].id] = i;
  std::vector<bool> removed(base.objects.size(), false);
  std::vector<WorldObject> added;
  uint32_t next_id = base.next_id;
  const double km = route.length() / 1000.0;
  const double s_min = cfg.route_margin_m, s_max = route.length() - cfg.route_margin_m;
  auto count = [&](double rate) { return rate <= 0 ? 0 : std::max<int>(1, static_cast<int>(std::lround(rate * km))); };
  auto in_range = [&](double s0, double s1) { return s0 >= s_min && s1 <= s_max; };
  Taken taken;
  const RoadLayout& road = city_cfg.road;

  auto record_removed = [&](const WorldObject& o) {
    ChangeRecord c;
    c.id = static_cast<uint32_t>(out.changes.size());
    c.type = ChangeType::kRemoved;
    c.kind = o.kind;
    c.base_object_id = o.id;
    c.has_before = true;
    c.before = GroundClippedBox(o.primitives, o.yaw, ground);
    c.volume_m3 = SolidVolume(o.primitives, ground);
    c.s = o.s;
    c.d = o.d;
    out.changes.push_back(c);
  };

  // 1. Building extensions.
  {
    std::vector<size_t> cand(base.buildings.size());
    for (size_t i = 0; i < cand.size(); ++i) cand[i] = i;
    Shuffle(&cand, rng);
    int want = count(cfg.buildings_extended_per_km);
    for (size_t ci : cand) {
      if (want == 0) break;
      const BuildingSite& site = base.buildings[ci];
      const double hw = 0.5 * site.frontage;
      const double b0 = site.s_center - hw, b1 = site.s_center + hw;
      const double height = site.height * rng.Uniform(0.45, 0.9);
      const double depth = site.depth * rng.Uniform(0.6, 1.0);
      double x0, x1, y0, y1, span0, span1;
      if (site.gap_after >= 5.0) {
        const double w = std::min(site.gap_after - 1.5, rng.Uniform(4.0, 10.0));
        x0 = hw - 0.25, x1 = hw + w, y0 = 0.15, y1 = depth;
        span0 = b0, span1 = b1 + w;
      } else if (site.gap_before >= 5.0) {
        const double w = std::min(site.gap_before - 1.5, rng.Uniform(4.0, 10.0));
        x0 = -hw - w, x1 = -hw + 0.25, y0 = 0.15, y1 = depth;
        span0 = b0 - w, span1 = b1;
      } else if (site.front_d - road.sidewalk_outer() >= 1.6) {
        const double e = rng.Uniform(1.0, site.front_d - road.sidewalk_outer() - 0.4);
        const double w = site.frontage * rng.Uniform(0.35, 0.8);
        const double xc = rng.Uniform(-hw + 0.5 * w, hw - 0.5 * w);
        x0 = xc - 0.5 * w, x1 = xc + 0.5 * w, y0 = -e, y1 = site.recess + 0.5;
        span0 = b0, span1 = b1;
      } else {
        continue;
      }
      if (!in_range(span0, span1) || !taken.Free(site.side, span0, span1)) continue;
      WorldObject annex;
      annex.id = next_id++;
      annex.kind = ObjectKind::kBuilding;
      annex.yaw = site.yaw;
      const double front_only = y0 < 0 ? rng.Uniform(3.2, 4.5) : height;
      const float refl = static_cast<float>(rng.Uniform(0.3, 0.7));
      annex.primitives.push_back(BuildingBox(route, ground, site, x0, x1, y0, y1, front_only, refl));
      annex.s = site.s_center + 0.5 * (x0 + x1);
      annex.d = site.side * (site.front_d + 0.5 * (y0 + y1));
      const WorldObject& old = base.objects[index.at(site.id)];
      ChangeRecord c;
      c.id = static_cast<uint32_t>(out.changes.size());
      c.type = ChangeType::kExtended;
      c.kind = ObjectKind::kBuilding;
      c.base_object_id = old.id;
      c.changed_object_id = annex.id;
      c.has_after = true;
      c.after = GroundClippedBox(annex.primitives, annex.yaw, ground);
      // The volume that appeared: the annex minus its overlap with the old building.
      std::vector<Primitive> both = old.primitives;
      both.insert(both.end(), annex.primitives.begin(), annex.primitives.end());
      c.volume_m3 = SolidVolume(both, ground) - SolidVolume(old.primitives, ground);
      c.s = annex.s;
      c.d = annex.d;
      out.changes.push_back(c);
      added.push_back(std::move(annex));
      taken.Add(site.side, span0, span1);
      --want;
    }
  }

  // 2-4. Removals: buildings, street lights, signs.
  auto remove_kind = [&](ObjectKind kind, double rate, double half_span) {
    std::vector<size_t> cand;
    for (size_t i = 0; i < base.objects.size(); ++i) {
      if (base.objects[i].kind == kind && !removed[i]) cand.push_back(i);
    }
    Shuffle(&cand, rng);
    int want = count(rate);
    for (size_t i : cand) {
      if (want == 0) break;
      const WorldObject& o = base.objects[i];
      double hs = half_span;
      if (kind == ObjectKind::kBuilding) {
        for (const auto& b : base.buildings) {
          if (b.id == o.id) hs = 0.5 * b.frontage;
        }
      }
      const int side = SideOf(o.d);
      if (!in_range(o.s - hs, o.s + hs) || !taken.Free(side, o.s - hs, o.s + hs)) continue;
      removed[i] = true;
      record_removed(o);
      taken.Add(side, o.s - hs, o.s + hs);
      --want;
    }
  };
  remove_kind(ObjectKind::kBuilding, cfg.buildings_removed_per_km, 0.0);
  remove_kind(ObjectKind::kPole, cfg.poles_removed_per_km, 1.0);
  remove_kind(ObjectKind::kSign, cfg.signs_removed_per_km, 1.0);

  // 5. Parked cars moved to a free slot on the same side.
  std::vector<bool> slot_used(base.slots.size(), false);
  {
    std::vector<size_t> cand;
    for (size_t i = 0; i < base.slots.size(); ++i) {
      if (base.slots[i].car_id != kNoObject) cand.push_back(i);
    }
    Shuffle(&cand, rng);
    int want = count(cfg.cars_moved_per_km);
    for (size_t si : cand) {
      if (want == 0) break;
      const ParkingSlot& from = base.slots[si];
      const double half = 0.5 * city_cfg.parking_slot_m;
      if (!in_range(from.s - half, from.s + half) || !taken.Free(from.side, from.s - half, from.s + half)) continue;
      std::vector<size_t> targets;
      for (size_t ti = 0; ti < base.slots.size(); ++ti) {
        const ParkingSlot& t = base.slots[ti];
        const double ds = std::abs(t.s - from.s);
        if (t.side != from.side || t.car_id != kNoObject || slot_used[ti] || ds < 8.0 || ds > 60.0) continue;
        if (!in_range(t.s - half, t.s + half) || !taken.Free(t.side, t.s - half, t.s + half)) continue;
        targets.push_back(ti);
      }
      if (targets.empty()) continue;
      const size_t ti = targets[static_cast<size_t>(rng.UniformInt(0, targets.size() - 1))];
      const ParkingSlot& to = base.slots[ti];
      const size_t oi = index.at(from.car_id);
      const WorldObject& car = base.objects[oi];
      const Vec2 p_from = route.ToWorld(car.s, car.d);
      const double s_to = to.s + rng.Uniform(-0.4, 0.4);
      const Vec2 p_to = route.ToWorld(s_to, car.d);
      const double yaw_to = route.Heading(s_to) + (from.side > 0 ? M_PI : 0.0) + rng.Uniform(-0.03, 0.03);
      WorldObject moved;
      moved.id = next_id++;
      moved.kind = ObjectKind::kParkedCar;
      moved.s = s_to;
      moved.d = car.d;
      moved.yaw = yaw_to;
      moved.primitives = MovePrimitives(car.primitives, ground, p_from, car.yaw, p_to, yaw_to);
      ChangeRecord c;
      c.id = static_cast<uint32_t>(out.changes.size());
      c.type = ChangeType::kMoved;
      c.kind = ObjectKind::kParkedCar;
      c.base_object_id = car.id;
      c.changed_object_id = moved.id;
      c.has_before = c.has_after = true;
      c.before = GroundClippedBox(car.primitives, car.yaw, ground);
      c.after = GroundClippedBox(moved.primitives, moved.yaw, ground);
      c.volume_m3 = SolidVolume(car.primitives, ground);
      c.s = 0.5 * (car.s + s_to);
      c.d = car.d;
      out.changes.push_back(c);
      removed[oi] = true;
      slot_used[si] = slot_used[ti] = true;
      taken.Add(from.side, from.s - half, from.s + half);
      taken.Add(to.side, to.s - half, to.s + half);
      added.push_back(std::move(moved));
      --want;
    }
  }

  // 6. Road-works barriers in three free consecutive parking slots.
  {
    std::vector<size_t> cand;
    for (size_t i = 0; i + 2 < base.slots.size(); ++i) {
      bool ok = true;
      for (size_t k = i; k < i + 3; ++k) {
        ok &= base.slots[k].side == base.slots[i].side && base.slots[k].car_id == kNoObject && !slot_used[k];
      }
      if (ok) cand.push_back(i);
    }
    Shuffle(&cand, rng);
    int want = count(cfg.barriers_added_per_km);
    for (size_t i : cand) {
      if (want == 0) break;
      const ParkingSlot& first = base.slots[i];
      const double s0 = first.s - 0.5 * city_cfg.parking_slot_m + 1.0;
      const int elements = static_cast<int>(rng.UniformInt(3, 6));
      const double s1 = s0 + elements * 2.25;
      if (!in_range(s0, s1) || !taken.Free(first.side, s0, s1)) continue;
      WorldObject b = MakeBarrier(next_id++, route, ground, road, s0, first.side, elements, rng);
      ChangeRecord c;
      c.id = static_cast<uint32_t>(out.changes.size());
      c.type = ChangeType::kAdded;
      c.kind = ObjectKind::kBarrier;
      c.changed_object_id = b.id;
      c.has_after = true;
      c.after = GroundClippedBox(b.primitives, b.yaw, ground);
      c.volume_m3 = SolidVolume(b.primitives, ground);
      c.s = b.s;
      c.d = b.d;
      out.changes.push_back(c);
      for (size_t k = i; k < i + 3; ++k) slot_used[k] = true;
      taken.Add(first.side, s0, s1);
      added.push_back(std::move(b));
      --want;
    }
  }

  for (size_t i = 0; i < base.objects.size(); ++i) {
    if (!removed[i]) out.objects.push_back(base.objects[i]);
  }
  for (auto& o : added) out.objects.push_back(std::move(o));
  return out;
}

}  // namespace hdmap::tools::sim
