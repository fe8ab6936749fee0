/// @file ground.hpp
/// @brief The simulated terrain: a gently sloped plane with a smooth long-wavelength undulation.
///
/// Height (world frame, metres): z = base + slope_x * x + slope_y * y + A * w(x / L + p1) * w(y / L + p2),
/// L = wavelength, where w is a "parabolic sine" of period 1 (w(u) = 16 f (1/2 - f) for the
/// fraction f = u - floor(u) < 1/2, its negative mirror above): C1-smooth, within 0.6 % of
/// sin(2 pi u) in shape, and cheap (no trig in the ray loop). The undulation is bounded by A and
/// its slope by 8 A / L per axis, which makes the ray test robust and fast:
/// a ray can only meet the terrain where its height above the plane is within [-A, A]; when the
/// ray is steeper than the undulation's largest slope the height along it is monotone and
/// safeguarded Newton converges in 2-3 steps; grazing rays march in steps first.
#pragma once

#include <cstdint>

#include "hdmap/tools/sim/geometry.hpp"

namespace hdmap::tools::sim {

struct GroundConfig {
  double base_height_m = 0.0;            ///< height of the plane at the world origin
  double slope_x = 0.012;                ///< dz/dx of the plane (1.2 % rising to the east)
  double slope_y = -0.006;               ///< dz/dy of the plane
  double undulation_amplitude_m = 0.25;  ///< A (>= 0)
  double undulation_wavelength_m = 140;  ///< > 0
};

class Ground {
 public:
  /// `seed` sets the undulation phases.
  Ground(const GroundConfig& config, uint64_t seed);

  double Height(double x, double y) const;
  /// (dz/dx, dz/dy) at (x, y).
  Vec2 Gradient(double x, double y) const;
  /// Unit upward normal at (x, y).
  Vec3 Normal(double x, double y) const;
  /// First crossing of the ray origin + t * dir (dir unit) from above the terrain to below it with
  /// t in (0, t_max] (to ~1e-6 m). A ray that starts below the terrain never hits it. `normal`
  /// (optional) receives the terrain normal at the hit.
  bool Intersect(const Vec3& origin, const Vec3& dir, double t_max, double* t, Vec3* normal = nullptr) const;
  /// Cheap bound without evaluating the terrain: if the ray can meet the terrain within t_max,
  /// returns true and the interval [*t_enter, *t_exit] (t_exit may exceed t_max) outside of which
  /// it cannot; the ray is certainly below the terrain at t_exit when t_exit is finite.
  bool Band(const Vec3& origin, const Vec3& dir, double t_max, double* t_enter, double* t_exit) const;
  /// Largest |height - plane| (= A).
  double amplitude() const { return a_; }
  const GroundConfig& config() const { return config_; }

 private:
  // f(t) = height of the ray above the terrain; *df = df/dt; *grad (optional) = terrain gradient.
  double F(const Vec3& o, const Vec3& d, double t, double* df, Vec2* grad = nullptr) const;

  GroundConfig config_;
  double a_, inv_l_, p1_, p2_;
};

}  // namespace hdmap::tools::sim
