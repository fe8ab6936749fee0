// Synthetic structured scenes with known geometry for registration tests (hdmap::testing).
#pragma once

#include <random>

#include "hdmap/core/geometry/pose.hpp"

namespace hdmap::testing {

using core::Points;
using core::Vec3;

/// Uniform random samples on an axis-aligned box's surface region: a rectangle spanned by two
/// axes at a fixed third coordinate.
inline void AddRect(Points& out, std::mt19937& rng, int fixed_axis, double fixed, double a0, double a1,
                    double b0, double b1, double spacing, double noise) {
  std::uniform_real_distribution<double> ua(a0, a1), ub(b0, b1);
  std::normal_distribution<double> n(0.0, noise);
  const int count = static_cast<int>((a1 - a0) * (b1 - b0) / (spacing * spacing));
  const int ax = (fixed_axis + 1) % 3, bx = (fixed_axis + 2) % 3;
  for (int i = 0; i < count; ++i) {
    Vec3 p;
    p[fixed_axis] = fixed + n(rng);
    p[ax] = ua(rng);
    p[bx] = ub(rng);
    out.push_back(p);
  }
}

inline void AddPole(Points& out, std::mt19937& rng, double x, double y, double radius, double height,
                    double spacing, double noise) {
  std::uniform_real_distribution<double> ua(0, 2 * M_PI), uh(0, height);
  std::normal_distribution<double> n(0.0, noise);
  const int count = static_cast<int>(2 * M_PI * radius * height / (spacing * spacing)) + 50;
  for (int i = 0; i < count; ++i) {
    const double a = ua(rng), r = radius + n(rng);
    out.emplace_back(x + r * std::cos(a), y + r * std::sin(a), uh(rng));
  }
}

/// A street block: sloped-free ground, facades with recesses on both sides, poles, a box (corner).
/// Every call with a different seed samples the same surfaces anew.
inline Points StreetScene(unsigned seed, double spacing = 0.15, double noise = 0.01) {
  std::mt19937 rng(seed);
  Points pts;
  AddRect(pts, rng, 2, 0.0, -25, 25, -12, 12, spacing, noise);        // ground (z = 0)
  for (double x0 = -25; x0 < 25; x0 += 10) {                           // facades with recesses
    const double depth = (static_cast<int>(x0) % 20 == 0) ? 0.0 : 1.2;
    AddRect(pts, rng, 1, 12 + depth, 0, 8, x0 + 0.5, x0 + 9.5, spacing, noise);   // axes z, x
    AddRect(pts, rng, 1, -12 - depth * 0.5, 0, 8, x0 + 0.5, x0 + 9.5, spacing, noise);
    AddRect(pts, rng, 0, x0 + 0.5, -12 - depth * 0.5, -12, 0, 8, spacing, noise);  // recess sides
  }
  for (double x = -20; x <= 20; x += 8) {
    AddPole(pts, rng, x, 9.0, 0.15, 6, spacing, noise);
    AddPole(pts, rng, x + 3, -9.0, 0.1, 4, spacing, noise);
  }
  AddRect(pts, rng, 0, 4.0, 2.0, 5.0, 0.0, 2.0, spacing, noise);   // a box: two faces and a top
  AddRect(pts, rng, 1, 2.0, 0.0, 2.0, 4.0, 7.0, spacing, noise);
  AddRect(pts, rng, 2, 2.0, 4.0, 7.0, 2.0, 5.0, spacing, noise);
  return pts;
}

/// A long straight corridor along x: floor, ceiling and two walls, nothing else.
inline Points CorridorScene(unsigned seed, double spacing = 0.15, double noise = 0.01) {
  std::mt19937 rng(seed);
  Points pts;
  AddRect(pts, rng, 2, 0.0, -40, 40, -2, 2, spacing, noise);   // floor
  AddRect(pts, rng, 2, 3.0, -40, 40, -2, 2, spacing, noise);   // ceiling
  AddRect(pts, rng, 1, 2.0, 0, 3, -40, 40, spacing, noise);    // walls (axes z, x)
  AddRect(pts, rng, 1, -2.0, 0, 3, -40, 40, spacing, noise);
  return pts;
}

}  // namespace hdmap::testing
