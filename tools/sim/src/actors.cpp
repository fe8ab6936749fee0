// Dynamic actors: shapes, motions along/across the street, ray tests (actors.hpp).
#include "hdmap/tools/sim/actors.hpp"

#include <algorithm>
#include <cmath>

#include "hdmap/tools/sim/city.hpp"

namespace hdmap::tools::sim {
namespace {

constexpr uint64_t kActorStream = 0xAC7025;

double WrapAngle(double a) { return std::remainder(a, 2.0 * M_PI); }

inline Vec3 RotZ(double c, double s, const Vec3& v) { return {c * v.x() - s * v.y(), s * v.x() + c * v.y(), v.z()}; }

std::vector<Primitive> CyclistShape(Rng& rng) {
  const float cloth = static_cast<float>(rng.Uniform(0.2, 0.5));
  std::vector<Primitive> p;
  p.push_back(MakeBox(Vec3(0, 0, 0.36), Vec3(0.85, 0.04, 0.33), 0, Material::kMetal, 0.4f));      // bicycle
  p.push_back(MakeBox(Vec3(0.05, 0, 0.84), Vec3(0.14, 0.15, 0.2), 0, Material::kPerson, cloth));  // legs
  p.push_back(MakeBox(Vec3(-0.05, 0, 1.3), Vec3(0.2, 0.2, 0.28), 0, Material::kPerson, cloth));   // torso
  p.push_back(MakeEllipsoid(Vec3(0.02, 0, 1.72), Vec3(0.11, 0.1, 0.13), 0, Material::kPerson, 0.3f));
  return p;
}

std::vector<Primitive> PedestrianShape(Rng& rng) {
  const double h = rng.Uniform(1.55, 1.9), r = rng.Uniform(0.17, 0.23);
  const float cloth = static_cast<float>(rng.Uniform(0.15, 0.5));
  std::vector<Primitive> p;
  p.push_back(MakeCylinder(0, 0, -0.05, 0.86 * h, r, Material::kPerson, cloth));
  p.push_back(MakeEllipsoid(Vec3(0, 0, h - 0.12), Vec3(0.1, 0.09, 0.12), 0, Material::kPerson, 0.3f));
  return p;
}

void SetBounds(Actor* a) {
  double rxy = 0.0, top = 0.0;
  for (const auto& p : a->shape) {
    const Aabb b = Bounds(p);
    for (const Vec3& c : {b.min, b.max}) rxy = std::max(rxy, std::hypot(std::abs(c.x()), std::abs(c.y())));
    rxy = std::max(rxy, std::hypot(std::max(std::abs(b.min.x()), std::abs(b.max.x())),
                                   std::max(std::abs(b.min.y()), std::abs(b.max.y()))));
    top = std::max(top, b.max.z());
  }
  a->half_height = 0.5 * top;
  a->radius = std::hypot(rxy, a->half_height) + 0.05;
}

}  // namespace

ActorSet::ActorSet(const Route* route, const Ground* ground, std::vector<Actor> actors, double knot_period_s)
    : route_(route), ground_(ground), actors_(std::move(actors)), period_(knot_period_s) {}

ActorState ActorSet::ExactState(size_t i, double t) const {
  const Actor& a = actors_[i];
  const auto& w = a.path;
  size_t k = 0;
  while (k + 2 < w.size() && t > w[k + 1].t) ++k;
  const ActorWaypoint& p0 = w[k];
  const ActorWaypoint& p1 = w[k + 1];
  const double dt = p1.t - p0.t;
  const double vs = (p1.s - p0.s) / dt, vd = (p1.d - p0.d) / dt;
  const double s = p0.s + vs * (t - p0.t), d = p0.d + vd * (t - p0.t);
  const Vec2 xy = route_->ToWorld(s, d);
  ActorState st;
  st.position = Vec3(xy.x(), xy.y(), ground_->Height(xy.x(), xy.y()));
  const double psi = route_->Heading(s);
  const Vec2 tan(std::cos(psi), std::sin(psi)), nor(-std::sin(psi), std::cos(psi));
  const Vec2 v = vs * (1.0 - route_->Curvature(s) * d) * tan + vd * nor;
  st.yaw = v.norm() > 1e-6 ? std::atan2(v.y(), v.x()) : psi;
  st.cos_yaw = std::cos(st.yaw);
  st.sin_yaw = std::sin(st.yaw);
  st.active = t >= a.active_from && t <= a.active_to;
  return st;
}

ActorState ActorSet::Lerp(const ActorState& a, const ActorState& b, double w) {
  ActorState st;
  st.position = a.position + w * (b.position - a.position);
  st.yaw = a.yaw + w * WrapAngle(b.yaw - a.yaw);
  st.cos_yaw = std::cos(st.yaw);
  st.sin_yaw = std::sin(st.yaw);
  st.active = a.active && b.active;
  return st;
}

ActorState ActorSet::State(size_t i, double t) const {
  const double k = std::floor(t / period_);
  const double t0 = k * period_;
  ActorState st = Lerp(ExactState(i, t0), ExactState(i, t0 + period_), (t - t0) / period_);
  st.active = t >= actors_[i].active_from && t <= actors_[i].active_to;
  return st;
}

bool IntersectActor(const Actor& actor, const ActorState& st, const Vec3& origin, const Vec3& dir, double t_min,
                    double t_max, double* t, Vec3* normal, const Primitive** prim) {
  if (!st.active) return false;
  // Bounding sphere around the actor's (0, 0, half_height), in the world frame.
  const Vec3 oc = origin - st.position - Vec3(0, 0, actor.half_height);
  const double b = oc.dot(dir);
  const double disc = b * b - (oc.squaredNorm() - actor.radius * actor.radius);
  if (disc < 0) return false;
  const double sq = std::sqrt(disc);
  if (-b + sq <= t_min || -b - sq >= t_max) return false;
  const double c = st.cos_yaw, s = st.sin_yaw;
  const Vec3 o = RotZ(c, -s, origin - st.position);
  const Vec3 d = RotZ(c, -s, dir);
  bool any = false;
  double best = t_max;
  Vec3 n_best;
  for (const auto& p : actor.shape) {
    double tt;
    Vec3 n;
    if (Intersect(p, o, d, t_min, best, &tt, &n)) {
      best = tt;
      n_best = n;
      *prim = &p;
      any = true;
    }
  }
  if (!any) return false;
  *t = best;
  *normal = RotZ(c, s, n_best);
  return true;
}

bool NearActor(const Actor& actor, const ActorState& st, const Vec3& p, double tolerance) {
  const Vec3 l = RotZ(st.cos_yaw, -st.sin_yaw, p - st.position);
  for (const auto& q : actor.shape) {
    if (Inside(q, l, -tolerance)) return true;
  }
  return false;
}

std::vector<Actor> GenerateActors(const ActorConfig& cfg, const World& world, const Trajectory& traj, uint32_t first_id,
                                  uint64_t seed) {
  Rng rng(seed, kActorStream);
  const Route& route = world.route();
  const RoadLayout& road = world.road();
  const double L = route.length();
  const int n = static_cast<int>(std::lround(std::max(0.0, cfg.actors_per_km) * L / 1000.0));
  const double duration = traj.Duration();
  const double lane = traj.config().lane_offset_m;
  const double walk_d = road.asphalt_edge() + 0.75 * road.sidewalk_width_m;
  const double bike_d = road.lane_width_m + 0.5 * road.bike_lane_width_m;
  std::vector<Actor> out;
  for (int i = 0; i < n; ++i) {
    Actor a;
    a.id = first_id + static_cast<uint32_t>(i);
    const double u = rng.Uniform();
    const double s_e = rng.Uniform(0.0, L);
    const double t_e = traj.TimeAt(s_e);
    if (u < cfg.car_share) {
      a.kind = ObjectKind::kCar;
      a.shape = CarShape(rng);
      if (rng.Bernoulli(0.7)) {
        // Oncoming, in the opposite lane (mirror of the ego lane).
        const double v = rng.Uniform(8.0, 14.0);
        a.path = {{t_e - 200.0, s_e + 200.0 * v, -lane}, {t_e + 200.0, s_e - 200.0 * v, -lane}};
      } else {
        // Lead car ahead in the ego lane: the gap closes from 90 m to g, holds, and opens again.
        const double g = rng.Uniform(15.0, 30.0);
        double t1 = rng.Uniform(15.0, 25.0), t2 = rng.Uniform(5.0, 20.0), t3 = rng.Uniform(15.0, 25.0);
        const double scale = std::min(1.0, duration / (t1 + t2 + t3));
        t1 *= scale, t2 *= scale, t3 *= scale;
        const double ta = rng.Uniform(0.0, std::max(0.0, duration - (t1 + t2 + t3)));
        const double tb = ta + t1 + t2 + t3;
        for (double t = ta; t <= tb + 1e-9; t += 0.5) {
          double gap;
          if (t < ta + t1)
            gap = 90.0 + (g - 90.0) * (t - ta) / std::max(t1, 1e-9);
          else if (t < ta + t1 + t2)
            gap = g;
          else
            gap = g + (90.0 - g) * (t - ta - t1 - t2) / std::max(t3, 1e-9);
          a.path.push_back({t, traj.ArcLength(t) + gap, lane});
        }
        if (a.path.size() < 2) a.path.push_back({ta + 1.0, traj.ArcLength(ta + 1.0) + 90.0, lane});
        a.active_from = ta;
        a.active_to = a.path.back().t;
      }
    } else if (u < cfg.car_share + cfg.cyclist_share) {
      a.kind = ObjectKind::kCyclist;
      a.shape = CyclistShape(rng);
      const double v = rng.Uniform(4.0, 7.0);
      if (rng.Bernoulli(0.5)) {
        a.path = {{t_e - 300.0, s_e - 300.0 * v, -bike_d}, {t_e + 300.0, s_e + 300.0 * v, -bike_d}};  // overtaken
      } else {
        a.path = {{t_e - 300.0, s_e + 300.0 * v, bike_d}, {t_e + 300.0, s_e - 300.0 * v, bike_d}};  // met
      }
    } else {
      a.kind = ObjectKind::kPedestrian;
      a.shape = PedestrianShape(rng);
      const double v = rng.Uniform(1.0, 1.6);
      const int along = rng.Bernoulli(0.5) ? 1 : -1;
      const bool crossing = rng.Bernoulli(cfg.crossing_share);
      bool placed = false;
      if (crossing) {
        // Find a crossing line free of parked cars, barriers and furniture.
        for (int attempt = 0; attempt < 30 && !placed; ++attempt) {
          const double s_c = rng.Uniform(0.0, L);
          bool free = true;
          for (double dd = -walk_d; dd <= walk_d && free; dd += 0.25) {
            for (double ds : {-0.35, 0.0, 0.35}) {
              const Vec2 xy = route.ToWorld(s_c + ds, dd);
              const double zg = world.ground().Height(xy.x(), xy.y());
              for (double h : {0.3, 1.0, 1.8}) {
                if (world.InsideAny(Vec3(xy.x(), xy.y(), zg + h), nullptr, 0.0)) free = false;
              }
            }
          }
          if (!free) continue;
          const int from = rng.Bernoulli(0.5) ? 1 : -1;
          const double d0 = from * walk_d, d1 = -from * walk_d;
          const double cross_t = 2.0 * walk_d / v;
          // Time in the ego lane band [lane - 1.4, lane + 1.4], relative to the crossing start.
          const double band0 = lane - 1.4, band1 = lane + 1.4;
          const double t_in = std::min(std::abs(band0 - d0), std::abs(band1 - d0)) / v;
          const double t_out = std::max(std::abs(band0 - d0), std::abs(band1 - d0)) / v;
          const double t_pass = traj.TimeAt(s_c);
          const double ts = rng.Bernoulli(0.5) ? t_pass - 1.5 - rng.Uniform(0.0, 4.0) - t_out
                                               : t_pass + 1.0 + rng.Uniform(0.0, 4.0) - t_in;
          a.path = {{ts - 60.0, s_c - along * 60.0 * v, d0},
                    {ts, s_c, d0},
                    {ts + cross_t, s_c, d1},
                    {ts + cross_t + 60.0, s_c + along * 60.0 * v, d1}};
          placed = true;
        }
      }
      if (!placed) {
        const int side = rng.Bernoulli(0.5) ? 1 : -1;
        const double s0 = s_e + rng.Uniform(-10.0, 10.0);
        a.path = {{t_e - 600.0, s0 - along * 600.0 * v, side * walk_d},
                  {t_e + 600.0, s0 + along * 600.0 * v, side * walk_d}};
      }
    }
    SetBounds(&a);
    out.push_back(std::move(a));
  }
  return out;
}

}  // namespace hdmap::tools::sim
