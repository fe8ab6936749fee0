/// @file geometry.hpp
/// @brief Analytic primitives of the simulated world and their ray/inside/surface queries.
///
/// Frame: every primitive is given in the simulator's world frame, a local ENU frame (x east,
/// y north, z up, metres) at the configured WGS84 origin (see simulator.hpp). Solids are upright:
/// a box or an ellipsoid may turn about z (yaw) only, a cylinder's axis is vertical. That is enough
/// for an urban street (facades, poles, cars, crowns) and keeps each intersection test a few dozen
/// flops. The ground is not a primitive: it is the height field in ground.hpp.
///
/// All functions are pure and thread-safe.
#pragma once

#include <cstdint>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"

namespace hdmap::tools::sim {

using core::Vec3;
using Vec2 = Eigen::Vector2d;

enum class Shape : uint8_t {
  kBox,       ///< oriented box: centre, half extents along its local x y z, yaw
  kCylinder,  ///< vertical cylinder: axis through centre.xy, radius half.x, from centre.z - half.z to centre.z + half.z
  kEllipsoid  ///< ellipsoid: centre, semi-axes half along its local x y z, yaw
};

/// What a surface is made of: sets the return's reflectivity class and extra range noise.
enum class Material : uint8_t {
  kTerrain,      ///< ground outside the road (grass, gravel, pavement)
  kAsphalt,      ///< road surface
  kLaneMarking,  ///< painted lines (retroreflective beads: bright)
  kConcrete,     ///< sidewalk, curbs, barriers' body
  kFacade,       ///< building walls
  kMetal,        ///< poles, sign posts, fence posts
  kSign,         ///< sign plates (retroreflective)
  kBark,         ///< tree trunks
  kFoliage,      ///< tree crowns (rough: extra range noise)
  kCarPaint,     ///< vehicle bodies
  kFence,        ///< fence panels
  kBarrier,      ///< road-works barrier (red/white retroreflective)
  kPerson,       ///< pedestrians and riders
};

/// One solid. Construct with MakeBox / MakeCylinder / MakeEllipsoid (they fill the cached trig).
struct Primitive {
  Shape shape = Shape::kBox;
  Material material = Material::kFacade;
  float reflectivity = 0.5f;  ///< diffuse reflectivity in [0, 1] (the intensity model's albedo)
  uint32_t object = 0;        ///< index of the owning object in its World (set by World)
  Vec3 center = Vec3::Zero();
  Vec3 half = Vec3::Ones();  ///< box half extents / (radius, radius, half height) / ellipsoid semi-axes
  double yaw = 0.0;          ///< rotation about z of the local frame (rad); cylinders ignore it
  double cos_yaw = 1.0, sin_yaw = 0.0;
};

Primitive MakeBox(const Vec3& center, const Vec3& half, double yaw, Material material, float reflectivity);
/// Vertical cylinder of `radius` around (x, y) from height z0 to z1 (z0 < z1).
Primitive MakeCylinder(double x, double y, double z0, double z1, double radius, Material material, float reflectivity);
Primitive MakeEllipsoid(const Vec3& center, const Vec3& semi_axes, double yaw, Material material, float reflectivity);

/// Axis-aligned bounding box.
struct Aabb {
  Vec3 min = Vec3::Constant(1e300);
  Vec3 max = Vec3::Constant(-1e300);
  bool Empty() const { return (min.array() > max.array()).any(); }
  void Extend(const Vec3& p) {
    min = min.cwiseMin(p);
    max = max.cwiseMax(p);
  }
  void Extend(const Aabb& b) {
    if (b.Empty()) return;
    min = min.cwiseMin(b.min);
    max = max.cwiseMax(b.max);
  }
  Aabb Dilated(double r) const {
    return Empty() ? *this : Aabb{(min.array() - r).matrix(), (max.array() + r).matrix()};
  }
  bool Contains(const Vec3& p) const { return (p.array() >= min.array()).all() && (p.array() <= max.array()).all(); }
  bool Intersects(const Aabb& b) const {
    return (min.array() <= b.max.array()).all() && (b.min.array() <= max.array()).all();
  }
  Vec3 Center() const { return 0.5 * (min + max); }
};

/// An upright oriented box (yaw only): what object and change truth report.
struct OrientedBox {
  Vec3 center = Vec3::Zero();
  Vec3 half = Vec3::Zero();  ///< half extents along the box's local x y z (m)
  double yaw = 0.0;          ///< rad, about z
  double Volume() const { return 8.0 * half.x() * half.y() * half.z(); }
};

/// Tight world AABB of a primitive.
Aabb Bounds(const Primitive& p);
/// The smallest upright box around a set of primitives, with the given yaw.
OrientedBox BoundingBox(const std::vector<Primitive>& prims, double yaw);
/// Solid volume of a primitive (m^3).
double Volume(const Primitive& p);

/// True if `x` lies inside the primitive by more than `margin` (m) from its surface (approximately
/// for ellipsoids: the margin is applied on the normalized radius).
bool Inside(const Primitive& p, const Vec3& x, double margin = 1e-6);

/// Nearest entry of the ray origin + t * dir (dir unit) into the primitive with t in (t_min, t_max).
/// On a hit returns true and sets *t and *normal (unit, world frame, outward). A ray that starts
/// inside the solid does not hit it (sensors are never inside geometry).
bool Intersect(const Primitive& p, const Vec3& origin, const Vec3& dir, double t_min, double t_max, double* t,
               Vec3* normal);

/// Appends points on the primitive's surface with spacing <= `spacing` (m) in both surface
/// directions (grids on box faces and cylinder sides/caps, latitude rings on ellipsoids).
void SampleSurface(const Primitive& p, double spacing, std::vector<Vec3>* out);

}  // namespace hdmap::tools::sim
