// Ray, inside and surface-sampling queries of the simulator's analytic primitives.
#include "hdmap/tools/sim/geometry.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace hdmap::tools::sim {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

Primitive Make(Shape shape, const Vec3& center, const Vec3& half, double yaw, Material material, float reflectivity) {
  Primitive p;
  p.shape = shape;
  p.center = center;
  p.half = half;
  p.yaw = yaw;
  p.cos_yaw = std::cos(yaw);
  p.sin_yaw = std::sin(yaw);
  p.material = material;
  p.reflectivity = reflectivity;
  return p;
}

// World vector -> primitive-local vector (rotation by -yaw about z).
inline Vec3 ToLocal(const Primitive& p, const Vec3& v) {
  return {p.cos_yaw * v.x() + p.sin_yaw * v.y(), -p.sin_yaw * v.x() + p.cos_yaw * v.y(), v.z()};
}
inline Vec3 ToWorld(const Primitive& p, const Vec3& v) {
  return {p.cos_yaw * v.x() - p.sin_yaw * v.y(), p.sin_yaw * v.x() + p.cos_yaw * v.y(), v.z()};
}

bool IntersectBox(const Primitive& p, const Vec3& origin, const Vec3& dir, double t_min, double t_max, double* t,
                  Vec3* normal) {
  const Vec3 o = ToLocal(p, origin - p.center);
  const Vec3 d = ToLocal(p, dir);
  double t_near = -kInf, t_far = kInf;
  int axis = -1;
  for (int i = 0; i < 3; ++i) {
    const double h = p.half[i];
    if (std::abs(d[i]) < 1e-15) {
      if (o[i] < -h || o[i] > h) return false;
      continue;
    }
    const double inv = 1.0 / d[i];
    double t1 = (-h - o[i]) * inv, t2 = (h - o[i]) * inv;
    if (t1 > t2) std::swap(t1, t2);
    if (t1 > t_near) {
      t_near = t1;
      axis = i;
    }
    t_far = std::min(t_far, t2);
    if (t_near > t_far || t_far <= t_min) return false;
  }
  if (axis < 0 || t_near <= t_min || t_near >= t_max) return false;  // inside, or out of the window
  *t = t_near;
  Vec3 n = Vec3::Zero();
  n[axis] = d[axis] > 0 ? -1.0 : 1.0;
  *normal = ToWorld(p, n);
  return true;
}

bool IntersectCylinder(const Primitive& p, const Vec3& origin, const Vec3& dir, double t_min, double t_max, double* t,
                       Vec3* normal) {
  const double ox = origin.x() - p.center.x(), oy = origin.y() - p.center.y();
  const double r = p.half.x();
  const double z0 = p.center.z() - p.half.z(), z1 = p.center.z() + p.half.z();
  const double a = dir.x() * dir.x() + dir.y() * dir.y();
  const double c = ox * ox + oy * oy - r * r;
  double ts1 = -kInf, ts2 = kInf;
  if (a < 1e-18) {
    if (c > 0) return false;
  } else {
    const double b = ox * dir.x() + oy * dir.y();  // half of the usual b
    const double disc = b * b - a * c;
    if (disc < 0) return false;
    const double sq = std::sqrt(disc);
    ts1 = (-b - sq) / a;
    ts2 = (-b + sq) / a;
  }
  double tz1 = -kInf, tz2 = kInf;
  if (std::abs(dir.z()) < 1e-15) {
    if (origin.z() < z0 || origin.z() > z1) return false;
  } else {
    tz1 = (z0 - origin.z()) / dir.z();
    tz2 = (z1 - origin.z()) / dir.z();
    if (tz1 > tz2) std::swap(tz1, tz2);
  }
  const double t_in = std::max(ts1, tz1), t_out = std::min(ts2, tz2);
  if (t_in > t_out || t_in <= t_min || t_in >= t_max) return false;
  *t = t_in;
  if (ts1 >= tz1) {
    const double hx = ox + t_in * dir.x(), hy = oy + t_in * dir.y();
    const double inv = 1.0 / std::max(std::hypot(hx, hy), 1e-12);
    *normal = Vec3(hx * inv, hy * inv, 0.0);
  } else {
    *normal = Vec3(0, 0, dir.z() < 0 ? 1.0 : -1.0);
  }
  return true;
}

bool IntersectEllipsoid(const Primitive& p, const Vec3& origin, const Vec3& dir, double t_min, double t_max, double* t,
                        Vec3* normal) {
  const Vec3 inv_h = p.half.cwiseInverse();
  const Vec3 o = ToLocal(p, origin - p.center).cwiseProduct(inv_h);
  const Vec3 d = ToLocal(p, dir).cwiseProduct(inv_h);
  const double a = d.squaredNorm();
  const double b = o.dot(d);
  const double c = o.squaredNorm() - 1.0;
  if (c <= 0) return false;  // origin inside
  const double disc = b * b - a * c;
  if (disc < 0) return false;
  const double t_in = (-b - std::sqrt(disc)) / a;
  if (t_in <= t_min || t_in >= t_max) return false;
  *t = t_in;
  const Vec3 q = o + t_in * d;                               // on the unit sphere
  *normal = ToWorld(p, q.cwiseProduct(inv_h)).normalized();  // gradient of the implicit
  return true;
}

// n + 1 evenly spaced values from -h to h, n = ceil(2h / spacing) >= 1.
int Steps(double length, double spacing) { return std::max(1, static_cast<int>(std::ceil(length / spacing - 1e-9))); }

}  // namespace

Primitive MakeBox(const Vec3& center, const Vec3& half, double yaw, Material material, float reflectivity) {
  return Make(Shape::kBox, center, half, yaw, material, reflectivity);
}

Primitive MakeCylinder(double x, double y, double z0, double z1, double radius, Material material, float reflectivity) {
  return Make(Shape::kCylinder, Vec3(x, y, 0.5 * (z0 + z1)), Vec3(radius, radius, 0.5 * (z1 - z0)), 0.0, material,
              reflectivity);
}

Primitive MakeEllipsoid(const Vec3& center, const Vec3& semi_axes, double yaw, Material material, float reflectivity) {
  return Make(Shape::kEllipsoid, center, semi_axes, yaw, material, reflectivity);
}

Aabb Bounds(const Primitive& p) {
  Vec3 e = p.half;
  const double c = std::abs(p.cos_yaw), s = std::abs(p.sin_yaw);
  switch (p.shape) {
    case Shape::kBox:
      e = Vec3(c * p.half.x() + s * p.half.y(), s * p.half.x() + c * p.half.y(), p.half.z());
      break;
    case Shape::kCylinder:
      e = p.half;
      break;
    case Shape::kEllipsoid:
      e = Vec3(std::hypot(p.half.x() * c, p.half.y() * s), std::hypot(p.half.x() * s, p.half.y() * c), p.half.z());
      break;
  }
  return Aabb{p.center - e, p.center + e};
}

OrientedBox BoundingBox(const std::vector<Primitive>& prims, double yaw) {
  OrientedBox box;
  box.yaw = yaw;
  if (prims.empty()) return box;
  Primitive frame = MakeBox(Vec3::Zero(), Vec3::Ones(), yaw, Material::kFacade, 0.f);
  Vec3 lo = Vec3::Constant(1e300), hi = Vec3::Constant(-1e300);
  std::vector<Vec3> pts;
  for (const auto& p : prims) {
    pts.clear();
    // Extremes of a primitive along the box axes: sample its silhouette densely enough (cheap: the
    // primitive counts per object are small) for curved shapes, exact corners for boxes.
    if (p.shape == Shape::kBox) {
      for (int i = 0; i < 8; ++i) {
        const Vec3 l((i & 1 ? 1 : -1) * p.half.x(), (i & 2 ? 1 : -1) * p.half.y(), (i & 4 ? 1 : -1) * p.half.z());
        pts.push_back(p.center + ToWorld(p, l));
      }
    } else {
      for (int i = 0; i < 64; ++i) {
        const double a = 2.0 * M_PI * i / 64.0;
        const Vec3 l(p.half.x() * std::cos(a), p.half.y() * std::sin(a), 0.0);
        const Vec3 w = p.center + ToWorld(p, l);
        pts.emplace_back(w.x(), w.y(), p.center.z() - p.half.z());
        pts.emplace_back(w.x(), w.y(), p.center.z() + p.half.z());
      }
    }
    for (const auto& w : pts) {
      const Vec3 l = ToLocal(frame, w);
      lo = lo.cwiseMin(l);
      hi = hi.cwiseMax(l);
    }
  }
  box.half = 0.5 * (hi - lo);
  box.center = ToWorld(frame, 0.5 * (hi + lo));
  return box;
}

double Volume(const Primitive& p) {
  switch (p.shape) {
    case Shape::kBox:
      return 8.0 * p.half.x() * p.half.y() * p.half.z();
    case Shape::kCylinder:
      return M_PI * p.half.x() * p.half.x() * 2.0 * p.half.z();
    case Shape::kEllipsoid:
      return 4.0 / 3.0 * M_PI * p.half.x() * p.half.y() * p.half.z();
  }
  return 0.0;
}

bool Inside(const Primitive& p, const Vec3& x, double margin) {
  const Vec3 l = ToLocal(p, x - p.center);
  switch (p.shape) {
    case Shape::kBox:
      return std::abs(l.x()) < p.half.x() - margin && std::abs(l.y()) < p.half.y() - margin &&
             std::abs(l.z()) < p.half.z() - margin;
    case Shape::kCylinder:
      return std::abs(l.z()) < p.half.z() - margin && std::hypot(l.x(), l.y()) < p.half.x() - margin;
    case Shape::kEllipsoid: {
      const double k = 1.0 - margin / p.half.minCoeff();
      return k > 0 && l.cwiseQuotient(p.half).squaredNorm() < k * k;
    }
  }
  return false;
}

bool Intersect(const Primitive& p, const Vec3& origin, const Vec3& dir, double t_min, double t_max, double* t,
               Vec3* normal) {
  switch (p.shape) {
    case Shape::kBox:
      return IntersectBox(p, origin, dir, t_min, t_max, t, normal);
    case Shape::kCylinder:
      return IntersectCylinder(p, origin, dir, t_min, t_max, t, normal);
    case Shape::kEllipsoid:
      return IntersectEllipsoid(p, origin, dir, t_min, t_max, t, normal);
  }
  return false;
}

void SampleSurface(const Primitive& p, double spacing, std::vector<Vec3>* out) {
  switch (p.shape) {
    case Shape::kBox: {
      for (int axis = 0; axis < 3; ++axis) {
        const int ua = (axis + 1) % 3, ub = (axis + 2) % 3;
        const int na = Steps(2 * p.half[ua], spacing), nb = Steps(2 * p.half[ub], spacing);
        for (int side = -1; side <= 1; side += 2) {
          for (int i = 0; i <= na; ++i) {
            for (int j = 0; j <= nb; ++j) {
              Vec3 l;
              l[axis] = side * p.half[axis];
              l[ua] = -p.half[ua] + 2 * p.half[ua] * i / na;
              l[ub] = -p.half[ub] + 2 * p.half[ub] * j / nb;
              out->push_back(p.center + ToWorld(p, l));
            }
          }
        }
      }
      break;
    }
    case Shape::kCylinder: {
      const double r = p.half.x();
      const int na = std::max(8, Steps(2 * M_PI * r, spacing)), nz = Steps(2 * p.half.z(), spacing);
      for (int i = 0; i < na; ++i) {
        const double a = 2 * M_PI * i / na;
        for (int j = 0; j <= nz; ++j) {
          out->emplace_back(p.center.x() + r * std::cos(a), p.center.y() + r * std::sin(a),
                            p.center.z() - p.half.z() + 2 * p.half.z() * j / nz);
        }
      }
      const int nr = Steps(r, spacing);
      for (int side = -1; side <= 1; side += 2) {
        const double z = p.center.z() + side * p.half.z();
        for (int k = 0; k <= nr; ++k) {
          const double rho = r * k / nr;
          const int nk = std::max(1, Steps(2 * M_PI * rho, spacing));
          for (int i = 0; i < nk; ++i) {
            const double a = 2 * M_PI * i / nk;
            out->emplace_back(p.center.x() + rho * std::cos(a), p.center.y() + rho * std::sin(a), z);
          }
        }
      }
      break;
    }
    case Shape::kEllipsoid: {
      const double rmax = p.half.maxCoeff(), rxy = std::max(p.half.x(), p.half.y());
      const int nlat = std::max(4, Steps(M_PI * rmax, spacing));
      for (int i = 0; i <= nlat; ++i) {
        const double th = M_PI * i / nlat;
        const int nlon = std::max(1, Steps(2 * M_PI * rxy * std::sin(th), spacing));
        for (int j = 0; j < nlon; ++j) {
          const double ph = 2 * M_PI * j / nlon;
          const Vec3 l(p.half.x() * std::sin(th) * std::cos(ph), p.half.y() * std::sin(th) * std::sin(ph),
                       p.half.z() * std::cos(th));
          out->push_back(p.center + ToWorld(p, l));
        }
      }
      break;
    }
  }
}

}  // namespace hdmap::tools::sim
