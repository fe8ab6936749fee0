#include "hdmap/tools/sim/inject.hpp"

#include <algorithm>
#include <limits>

namespace hdmap::tools::sim {

double RayEntersBox(const core::Vec3& o, const core::Vec3& d, const InjectedBox& b) {
  // Slab test: the interval of t over which the ray is inside every pair of planes.
  double t0 = 0.0, t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-12) {
      if (o[a] < b.lo[a] || o[a] > b.hi[a]) return -1.0;
      continue;
    }
    double ta = (b.lo[a] - o[a]) / d[a], tb = (b.hi[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return -1.0;
  }
  return t0;
}

size_t OccludeWithBox(const core::Vec3& origin, const InjectedBox& box, std::vector<core::Vec3>* points) {
  size_t moved = 0;
  for (core::Vec3& p : *points) {
    const core::Vec3 v = p - origin;
    const double range = v.norm();
    if (!(range > 1e-6)) continue;
    const core::Vec3 d = v / range;
    const double t = RayEntersBox(origin, d, box);
    if (t < 0.0 || t >= range) continue;
    p = origin + d * t;
    ++moved;
  }
  return moved;
}

}  // namespace hdmap::tools::sim
