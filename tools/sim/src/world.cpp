// Static world: object registry, 2D grid over primitive footprints, ray casting (world.hpp).
#include "hdmap/tools/sim/world.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "hdmap/tools/sim/rng.hpp"

namespace hdmap::tools::sim {
namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
}  // namespace

std::string_view ObjectKindName(ObjectKind kind) {
  switch (kind) {
    case ObjectKind::kSidewalk:
      return "sidewalk";
    case ObjectKind::kBuilding:
      return "building";
    case ObjectKind::kPole:
      return "pole";
    case ObjectKind::kSign:
      return "sign";
    case ObjectKind::kTree:
      return "tree";
    case ObjectKind::kParkedCar:
      return "parked_car";
    case ObjectKind::kFence:
      return "fence";
    case ObjectKind::kBarrier:
      return "barrier";
    case ObjectKind::kCar:
      return "car";
    case ObjectKind::kCyclist:
      return "cyclist";
    case ObjectKind::kPedestrian:
      return "pedestrian";
  }
  return "unknown";
}

World::World(const Route* route, const Ground* ground, const RoadLayout& road, std::vector<WorldObject> objects,
             double cell_m)
    : route_(route), ground_(ground), road_(road), objects_(std::move(objects)), cell_(cell_m) {
  for (uint32_t oi = 0; oi < objects_.size(); ++oi) {
    for (auto p : objects_[oi].primitives) {
      p.object = oi;
      prims_.push_back(p);
    }
  }
  gc_ = std::cos(route_->mean_heading());
  gs_ = std::sin(route_->mean_heading());
  Aabb all;
  std::vector<Aabb> bounds(prims_.size());
  for (size_t i = 0; i < prims_.size(); ++i) {
    bounds[i] = GridBounds(prims_[i]);
    all.Extend(bounds[i]);
  }
  // The grid also covers the road along the whole route, so terrain material lookups find cells.
  for (double s = route_->s_begin(); s <= route_->s_end(); s += 2.0) {
    for (double d : {-road_.asphalt_edge(), road_.asphalt_edge()}) {
      const Vec2 c = route_->ToWorld(s, d);
      const Vec2 g = ToGrid(c.x(), c.y());
      all.Extend(Vec3(g.x(), g.y(), 0.0));
    }
  }
  all = all.Dilated(cell_);
  x0_ = std::floor(all.min.x() / cell_) * cell_;
  y0_ = std::floor(all.min.y() / cell_) * cell_;
  nx_ = std::max(1, static_cast<int>(std::ceil((all.max.x() - x0_) / cell_)));
  ny_ = std::max(1, static_cast<int>(std::ceil((all.max.y() - y0_) / cell_)));
  top_ = all.Empty() ? 0.0 : all.max.z();
  const size_t ncells = static_cast<size_t>(nx_) * ny_;
  std::vector<uint32_t> counts(ncells + 1, 0);
  std::vector<float> tops(ncells, -std::numeric_limits<float>::infinity());
  auto for_cells = [&](const Aabb& b, auto&& fn) {
    const int ix0 = std::clamp(static_cast<int>(std::floor((b.min.x() - x0_) / cell_)), 0, nx_ - 1);
    const int ix1 = std::clamp(static_cast<int>(std::floor((b.max.x() - x0_) / cell_)), 0, nx_ - 1);
    const int iy0 = std::clamp(static_cast<int>(std::floor((b.min.y() - y0_) / cell_)), 0, ny_ - 1);
    const int iy1 = std::clamp(static_cast<int>(std::floor((b.max.y() - y0_) / cell_)), 0, ny_ - 1);
    for (int iy = iy0; iy <= iy1; ++iy) {
      for (int ix = ix0; ix <= ix1; ++ix) fn(static_cast<size_t>(iy) * nx_ + ix);
    }
  };
  for (const auto& b : bounds) {
    for_cells(b, [&](size_t c) {
      ++counts[c + 1];
      tops[c] = std::max(tops[c], static_cast<float>(b.max.z()));
    });
  }
  for (size_t c = 0; c < ncells; ++c) counts[c + 1] += counts[c];
  cell_prims_.resize(counts[ncells]);
  cell_z_.resize(counts[ncells]);
  std::vector<uint32_t> fill(counts.begin(), counts.end() - 1);
  for (uint32_t i = 0; i < prims_.size(); ++i) {
    const Aabb& b = bounds[i];
    const std::pair<float, float> z(std::nextafter(static_cast<float>(b.min.z()), -1e30f),
                                    std::nextafter(static_cast<float>(b.max.z()), 1e30f));
    for_cells(b, [&](size_t c) {
      cell_z_[fill[c]] = z;
      cell_prims_[fill[c]++] = i;
    });
  }
  cells_.resize(ncells);
  const double reach = road_.asphalt_edge() + cell_ * 0.75;
  for (int iy = 0; iy < ny_; ++iy) {
    for (int ix = 0; ix < nx_; ++ix) {
      const size_t c = static_cast<size_t>(iy) * nx_ + ix;
      double s, d;
      int seg = -1;
      route_->ProjectPolyline(FromGrid(x0_ + (ix + 0.5) * cell_, y0_ + (iy + 0.5) * cell_), &s, &d, -1, &seg);
      cells_[c] = Cell{counts[c], counts[c + 1], tops[c], std::abs(d) < reach, seg};
    }
  }
}

bool World::CellIndex(double x, double y, int* ix, int* iy) const {
  const Vec2 g = ToGrid(x, y);
  *ix = static_cast<int>(std::floor((g.x() - x0_) / cell_));
  *iy = static_cast<int>(std::floor((g.y() - y0_) / cell_));
  return *ix >= 0 && *iy >= 0 && *ix < nx_ && *iy < ny_;
}

Aabb World::GridBounds(const Primitive& p) const {
  Primitive q = p;
  const Vec2 c = ToGrid(p.center.x(), p.center.y());
  q.center.x() = c.x();
  q.center.y() = c.y();
  q.yaw = p.yaw - route_->mean_heading();
  q.cos_yaw = std::cos(q.yaw);
  q.sin_yaw = std::sin(q.yaw);
  return Bounds(q);
}

const WorldObject* World::FindObject(uint32_t id) const {
  for (const auto& o : objects_) {
    if (o.id == id) return &o;
  }
  return nullptr;
}

void World::TerrainSurface(double x, double y, Material* material, float* reflectivity) const {
  int ix, iy;
  // Slight large-scale variation of the albedo (patches of 2 m), a pure function of position.
  const uint64_t patch = Hash64(static_cast<uint64_t>(static_cast<int64_t>(std::floor(x * 0.5))),
                                static_cast<uint64_t>(static_cast<int64_t>(std::floor(y * 0.5))), 0x7E77);
  const float jitter = static_cast<float>(0.04 * (ToUniform(patch) - 0.5));
  const Cell* cell = CellIndex(x, y, &ix, &iy) ? &cells_[static_cast<size_t>(iy) * nx_ + ix] : nullptr;
  if (cell != nullptr && cell->near_road) {
    double s, d;
    route_->ProjectPolyline(Vec2(x, y), &s, &d, cell->segment);
    const double ad = std::abs(d), hw = 0.5 * road_.marking_width_m;
    if (ad < road_.asphalt_edge()) {
      const double period = road_.dash_length_m + road_.dash_gap_m;
      const double phase = s - std::floor(s / period) * period;
      const bool marking = (ad < hw && phase < road_.dash_length_m) || std::abs(ad - road_.lane_width_m) < hw ||
                           std::abs(ad - road_.lane_width_m - road_.bike_lane_width_m) < hw;
      *material = marking ? Material::kLaneMarking : Material::kAsphalt;
      *reflectivity = marking ? 0.75f + jitter : 0.09f + 0.5f * jitter;
      return;
    }
  }
  *material = Material::kTerrain;
  *reflectivity = 0.22f + jitter;
}

bool World::Cast(const Vec3& o, const Vec3& d, double max_range, Hit* hit) const {
  // The terrain is only evaluated when no object is hit before the ray enters the terrain's
  // height band; until then the band's far end bounds the ray (it is below the terrain there).
  double band_in = 0.0, band_out = 0.0;
  const bool may_hit_ground = ground_->Band(o, d, max_range, &band_in, &band_out);
  double t_best = may_hit_ground ? std::min(max_range, band_out) : max_range;
  const Primitive* best = nullptr;
  Vec3 best_normal = Vec3::UnitZ();

  // Clip the ray's xy projection (in the grid frame: same t) to the grid rectangle.
  double t0 = 0.0, t1 = t_best;
  const double xmin = x0_, xmax = x0_ + nx_ * cell_, ymin = y0_, ymax = y0_ + ny_ * cell_;
  const Vec2 og = ToGrid(o.x(), o.y()), dg = ToGrid(d.x(), d.y());
  const double dx = dg.x(), dy = dg.y();
  auto clip = [&](double oc, double dc, double lo, double hi) {
    if (std::abs(dc) < 1e-15) return oc >= lo && oc <= hi;
    double ta = (lo - oc) / dc, tb = (hi - oc) / dc;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    return t0 <= t1;
  };
  if (clip(og.x(), dx, xmin, xmax) && clip(og.y(), dy, ymin, ymax)) {
    const double px = og.x() + t0 * dx, py = og.y() + t0 * dy;
    int ix = std::clamp(static_cast<int>(std::floor((px - x0_) / cell_)), 0, nx_ - 1);
    int iy = std::clamp(static_cast<int>(std::floor((py - y0_) / cell_)), 0, ny_ - 1);
    const int step_x = dx > 0 ? 1 : -1, step_y = dy > 0 ? 1 : -1;
    const double tdx = std::abs(dx) < 1e-15 ? kInf : cell_ / std::abs(dx);
    const double tdy = std::abs(dy) < 1e-15 ? kInf : cell_ / std::abs(dy);
    double tmx = std::abs(dx) < 1e-15 ? kInf : (x0_ + (ix + (dx > 0 ? 1 : 0)) * cell_ - og.x()) / dx;
    double tmy = std::abs(dy) < 1e-15 ? kInf : (y0_ + (iy + (dy > 0 ? 1 : 0)) * cell_ - og.y()) / dy;
    double t_in = t0;
    uint32_t recent[8] = {~0u, ~0u, ~0u, ~0u, ~0u, ~0u, ~0u, ~0u};
    unsigned recent_pos = 0;
    for (;;) {
      const double t_out = std::min(tmx, tmy);
      const Cell& cell = cells_[static_cast<size_t>(iy) * nx_ + ix];
      if (cell.begin != cell.end) {
        const double te = std::min(t_out, t_best);
        const double za = o.z() + t_in * d.z(), zb = o.z() + te * d.z();
        const float z_low = static_cast<float>(std::min(za, zb)), z_high = static_cast<float>(std::max(za, zb));
        if (z_low <= cell.top) {
          for (uint32_t k = cell.begin; k < cell.end; ++k) {
            // The ray's height range inside the cell against the primitive's (conservative floats).
            if (cell_z_[k].second < z_low || cell_z_[k].first > z_high) continue;
            const uint32_t pi = cell_prims_[k];
            bool seen = false;
            for (uint32_t r : recent) seen |= (r == pi);
            if (seen) continue;
            recent[recent_pos++ & 7u] = pi;
            double t;
            Vec3 n;
            if (Intersect(prims_[pi], o, d, 1e-6, t_best, &t, &n)) {
              t_best = t;
              best = &prims_[pi];
              best_normal = n;
            }
          }
        }
      }
      if (t_best <= t_out) break;
      if (d.z() > 0 && o.z() + t_out * d.z() > top_) break;
      if (t_out >= t1) break;
      t_in = t_out;
      if (tmx < tmy) {
        ix += step_x;
        tmx += tdx;
        if (ix < 0 || ix >= nx_) break;
      } else {
        iy += step_y;
        tmy += tdy;
        if (iy < 0 || iy >= ny_) break;
      }
    }
  }
  double tg = 0.0;
  Vec3 ground_normal;
  bool ground_hit = false;
  if (may_hit_ground && (best == nullptr || t_best > band_in)) {
    ground_hit = ground_->Intersect(o, d, best ? t_best : max_range, &tg, &ground_normal);
    if (ground_hit && best != nullptr && tg >= t_best) ground_hit = false;
    if (ground_hit) best = nullptr;
  }
  if (best != nullptr) {
    hit->range = t_best;
    hit->point = o + t_best * d;
    hit->normal = best_normal;
    hit->material = best->material;
    hit->reflectivity = best->reflectivity;
    const WorldObject& obj = objects_[best->object];
    hit->object_id = obj.id;
    hit->kind = obj.kind;
    return true;
  }
  if (ground_hit) {
    hit->range = tg;
    hit->point = o + tg * d;
    hit->normal = ground_normal;
    TerrainSurface(hit->point.x(), hit->point.y(), &hit->material, &hit->reflectivity);
    hit->object_id = kGroundObjectId;
    hit->kind = ObjectKind::kSidewalk;
    return true;
  }
  return false;
}

void World::Query(const Aabb& box, std::vector<const Primitive*>* out) const {
  out->clear();
  Aabb g;  // the world box's footprint in the grid frame
  for (int i = 0; i < 4; ++i) {
    const Vec2 c = ToGrid(i & 1 ? box.max.x() : box.min.x(), i & 2 ? box.max.y() : box.min.y());
    g.Extend(Vec3(c.x(), c.y(), 0.0));
  }
  const int ix0 = std::clamp(static_cast<int>(std::floor((g.min.x() - x0_) / cell_)), 0, nx_ - 1);
  const int ix1 = std::clamp(static_cast<int>(std::floor((g.max.x() - x0_) / cell_)), 0, nx_ - 1);
  const int iy0 = std::clamp(static_cast<int>(std::floor((g.min.y() - y0_) / cell_)), 0, ny_ - 1);
  const int iy1 = std::clamp(static_cast<int>(std::floor((g.max.y() - y0_) / cell_)), 0, ny_ - 1);
  std::vector<uint32_t> ids;
  for (int iy = iy0; iy <= iy1; ++iy) {
    for (int ix = ix0; ix <= ix1; ++ix) {
      const Cell& c = cells_[static_cast<size_t>(iy) * nx_ + ix];
      for (uint32_t k = c.begin; k < c.end; ++k) ids.push_back(cell_prims_[k]);
    }
  }
  std::sort(ids.begin(), ids.end());
  ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
  for (uint32_t i : ids) {
    if (Bounds(prims_[i]).Intersects(box)) out->push_back(&prims_[i]);
  }
}

bool World::InsideAny(const Vec3& p, const Primitive* except, double margin) const {
  int ix, iy;
  if (!CellIndex(p.x(), p.y(), &ix, &iy)) return false;
  const Cell& c = cells_[static_cast<size_t>(iy) * nx_ + ix];
  for (uint32_t k = c.begin; k < c.end; ++k) {
    const Primitive& q = prims_[cell_prims_[k]];
    if (&q != except && Inside(q, p, margin)) return true;
  }
  return false;
}

}  // namespace hdmap::tools::sim
