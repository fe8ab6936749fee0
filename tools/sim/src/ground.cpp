// Terrain height field and its ray test (see ground.hpp for the bound that makes it robust).
#include "hdmap/tools/sim/ground.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "hdmap/tools/sim/rng.hpp"

namespace hdmap::tools::sim {
namespace {

// Parabolic sine of period 1 and its derivative (per unit of u).
inline double Wave(double u, double* dw) {
  const double f = u - std::floor(u);
  if (f < 0.5) {
    *dw = 16.0 * (0.5 - 2.0 * f);
    return 16.0 * f * (0.5 - f);
  }
  *dw = -16.0 * (1.5 - 2.0 * f);
  return -16.0 * (f - 0.5) * (1.0 - f);
}

}  // namespace

Ground::Ground(const GroundConfig& config, uint64_t seed)
    : config_(config), a_(std::max(0.0, config.undulation_amplitude_m)), inv_l_(1.0 / config.undulation_wavelength_m) {
  Rng rng(seed, 0x6A0D);
  p1_ = rng.Uniform();
  p2_ = rng.Uniform();
}

double Ground::Height(double x, double y) const {
  double dx, dy;
  return config_.base_height_m + config_.slope_x * x + config_.slope_y * y +
         a_ * Wave(x * inv_l_ + p1_, &dx) * Wave(y * inv_l_ + p2_, &dy);
}

Vec2 Ground::Gradient(double x, double y) const {
  double dx, dy;
  const double wx = Wave(x * inv_l_ + p1_, &dx), wy = Wave(y * inv_l_ + p2_, &dy);
  return {config_.slope_x + a_ * inv_l_ * dx * wy, config_.slope_y + a_ * inv_l_ * wx * dy};
}

Vec3 Ground::Normal(double x, double y) const {
  const Vec2 g = Gradient(x, y);
  return Vec3(-g.x(), -g.y(), 1.0).normalized();
}

double Ground::F(const Vec3& o, const Vec3& d, double t, double* df, Vec2* grad) const {
  const double x = o.x() + t * d.x(), y = o.y() + t * d.y();
  double dwx, dwy;
  const double wx = Wave(x * inv_l_ + p1_, &dwx), wy = Wave(y * inv_l_ + p2_, &dwy);
  const double h = config_.base_height_m + config_.slope_x * x + config_.slope_y * y + a_ * wx * wy;
  const double gx = config_.slope_x + a_ * inv_l_ * dwx * wy, gy = config_.slope_y + a_ * inv_l_ * wx * dwy;
  *df = d.z() - gx * d.x() - gy * d.y();
  if (grad) *grad = Vec2(gx, gy);
  return o.z() + t * d.z() - h;
}

bool Ground::Band(const Vec3& o, const Vec3& d, double t_max, double* t_enter, double* t_exit) const {
  const double h0 = o.z() - (config_.base_height_m + config_.slope_x * o.x() + config_.slope_y * o.y());
  const double q = d.z() - config_.slope_x * d.x() - config_.slope_y * d.y();
  if (q >= 0) {
    if (h0 >= a_) return false;
    *t_enter = 0.0;
    *t_exit = std::numeric_limits<double>::infinity();
    return true;
  }
  *t_enter = std::max(0.0, (h0 - a_) / -q);
  *t_exit = (h0 + a_) / -q;
  return *t_enter <= t_max && *t_exit > 0;
}

bool Ground::Intersect(const Vec3& o, const Vec3& d, double t_max, double* t_hit, Vec3* normal) const {
  // Height above the plane along the ray: h(t) = h0 + q t; the terrain lies within |h| <= A.
  const double h0 = o.z() - (config_.base_height_m + config_.slope_x * o.x() + config_.slope_y * o.y());
  const double q = d.z() - config_.slope_x * d.x() - config_.slope_y * d.y();
  double df = 0;
  if (h0 <= a_ && F(o, d, 0.0, &df) <= 0) return false;  // starts below the terrain
  if (q >= 0 && h0 >= a_) return false;                  // above the undulation band and not descending
  double lo = 0, hi = t_max;
  bool hi_below = false;  // f(hi) <= 0 known
  if (q < 0) {
    lo = std::max(0.0, (h0 - a_) / -q);      // before: above the band
    const double band_end = (h0 + a_) / -q;  // after: below the band
    if (band_end <= t_max) hi = band_end, hi_below = true;
  }
  if (lo > hi) return false;
  const double slope_bound = 8.0 * a_ * inv_l_ * (std::abs(d.x()) + std::abs(d.y()));
  double t;
  if (q < 0 && -q > 1.05 * slope_bound) {
    // f is strictly decreasing: a unique root iff f(hi) <= 0. Start at the plane's crossing.
    if (!hi_below && F(o, d, hi, &df) > 0) return false;
    t = std::clamp(h0 / -q, lo, hi);
  } else {
    // Grazing: march to the first sign change (steps short against the undulation wavelength).
    const double step = std::min(1.0, 0.01 / std::max(inv_l_, 1e-12));
    double ta = lo;
    bool found = false;
    while (ta < hi) {
      const double tn = std::min(hi, ta + step);
      if (F(o, d, tn, &df) <= 0) {
        hi = tn;
        found = true;
        break;
      }
      ta = tn;
    }
    if (!found) return false;
    lo = ta;
    t = 0.5 * (lo + hi);
  }
  // Safeguarded Newton on the bracket [lo, hi] with f(lo) > 0 >= f(hi).
  Vec2 grad;
  for (int it = 0; it < 40; ++it) {
    const double f = F(o, d, t, &df, &grad);
    if (f > 0)
      lo = t;
    else
      hi = t;
    if (std::abs(f) < 1e-7 || hi - lo < 1e-7) break;
    double tn = df < 0 ? t - f / df : 0.5 * (lo + hi);
    if (!(tn > lo && tn < hi)) tn = 0.5 * (lo + hi);
    // Newton converges quadratically here (|f''| <= 32 A / L^2 is tiny against |f'|): after a step
    // below 1 mm the remaining error is ~1e-9 m, so take it without another evaluation.
    const bool done = df < 0 && std::abs(tn - t) < 1e-3 && tn > lo && tn < hi;
    t = tn;
    if (done) break;
  }
  if (t <= 0 || t > t_max) return false;
  *t_hit = t;
  if (normal) *normal = Vec3(-grad.x(), -grad.y(), 1.0).normalized();
  return true;
}

}  // namespace hdmap::tools::sim
