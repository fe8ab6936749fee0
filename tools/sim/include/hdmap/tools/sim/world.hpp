/// @file world.hpp
/// @brief A static simulated world (terrain + objects made of primitives) and its fast ray caster.
///
/// The world frame is the simulator's local ENU frame (metres). Objects (buildings, poles, signs,
/// trees, parked cars, fences, sidewalk slabs, barriers) are lists of upright primitives
/// (geometry.hpp); the terrain is the Ground height field, and its surface material (asphalt,
/// lane markings, terrain) follows the road cross-section (RoadLayout) around the Route.
///
/// Acceleration: a uniform 2D grid over the primitives' xy footprints (CSR cell lists, default
/// 4 m cells) with the highest primitive top per cell. The grid's axes follow the street's mean
/// heading, so its size grows with the route length only (a corridor, not a square). A ray first meets the terrain
/// (which bounds its length), then walks the grid cells its xy projection crosses (Amanatides-Woo 2D DDA), skips cells
/// whose contents lie entirely below the ray, stops once a hit precedes the current cell's exit, and stops when it
/// climbs above every object.
///
/// Thread-safety: immutable after construction; Cast and the queries are const and thread-safe.
#pragma once

#include <cstdint>
#include <memory>
#include <string_view>
#include <vector>

#include "hdmap/tools/sim/geometry.hpp"
#include "hdmap/tools/sim/ground.hpp"
#include "hdmap/tools/sim/route.hpp"

namespace hdmap::tools::sim {

enum class ObjectKind : uint8_t {
  kSidewalk,    ///< raised sidewalk slab (its road-side face is the curb)
  kBuilding,    ///< facade boxes with recesses (and, in the changed world, extensions)
  kPole,        ///< street light: pole, arm, lamp head
  kSign,        ///< traffic sign: post and plate
  kTree,        ///< trunk and a crown of overlapping blobs
  kParkedCar,   ///< body, cabin, wheels
  kFence,       ///< panel and posts across a gap between buildings
  kBarrier,     ///< road-works barrier elements (changed world only)
  kCar,         ///< dynamic actor
  kCyclist,     ///< dynamic actor
  kPedestrian,  ///< dynamic actor
};
std::string_view ObjectKindName(ObjectKind kind);

/// One object: what truth files refer to by id.
struct WorldObject {
  uint32_t id = 0;  ///< unique within a world; the changed world keeps the base ids of what it keeps
  ObjectKind kind = ObjectKind::kBuilding;
  double s = 0.0, d = 0.0;  ///< route coordinates of the object's reference point (m)
  double yaw = 0.0;         ///< yaw of its reported bounding box (rad)
  std::vector<Primitive> primitives;
};

/// Street cross-section, metres from the centreline, the same on both sides. From the centre
/// outwards: a driving lane, a bike lane, a parking lane, then the raised sidewalk; buildings stand
/// beyond the sidewalk.
struct RoadLayout {
  double lane_width_m = 3.5;
  double bike_lane_width_m = 1.5;
  double parking_width_m = 2.3;
  double sidewalk_width_m = 3.0;
  double curb_height_m = 0.15;
  double marking_width_m = 0.15;
  double dash_length_m = 3.0;  ///< centre line: dashes of this length ...
  double dash_gap_m = 6.0;     ///< ... separated by gaps of this length
  double asphalt_edge() const { return lane_width_m + bike_lane_width_m + parking_width_m; }
  double sidewalk_outer() const { return asphalt_edge() + sidewalk_width_m; }
};

/// Terrain hits report this object id.
inline constexpr uint32_t kGroundObjectId = 0xFFFFFFFFu;

struct Hit {
  double range = 0.0;  ///< ray parameter t (m; the ray direction is unit)
  Vec3 point = Vec3::Zero();
  Vec3 normal = Vec3::UnitZ();  ///< outward unit normal
  Material material = Material::kTerrain;
  float reflectivity = 0.0f;
  uint32_t object_id = kGroundObjectId;
  ObjectKind kind = ObjectKind::kSidewalk;  ///< meaningless for terrain hits
};

class World {
 public:
  /// `route` and `ground` must outlive the world. Object ids must be unique.
  World(const Route* route, const Ground* ground, const RoadLayout& road, std::vector<WorldObject> objects,
        double cell_m = 4.0);

  /// First surface along origin + t * dir (dir unit) with t in (0, max_range]: terrain or object.
  bool Cast(const Vec3& origin, const Vec3& dir, double max_range, Hit* hit) const;

  /// Terrain surface class and reflectivity at (x, y): asphalt, lane markings or terrain.
  void TerrainSurface(double x, double y, Material* material, float* reflectivity) const;

  /// Primitives whose bounds intersect `box` (each once).
  void Query(const Aabb& box, std::vector<const Primitive*>* out) const;
  /// True if p is strictly inside any primitive other than `except` (may be null).
  bool InsideAny(const Vec3& p, const Primitive* except, double margin = 1e-6) const;

  const std::vector<WorldObject>& objects() const { return objects_; }
  /// The object with this id, or null.
  const WorldObject* FindObject(uint32_t id) const;
  const Route& route() const { return *route_; }
  const Ground& ground() const { return *ground_; }
  const RoadLayout& road() const { return road_; }
  size_t primitive_count() const { return prims_.size(); }
  /// Highest point of any object (m).
  double top() const { return top_; }

 private:
  struct Cell {
    uint32_t begin, end;  // range in cell_prims_ / cell_z_
    float top;            // highest primitive top in the cell
    bool near_road;       // terrain material lookups need the road cross-section
    int32_t segment;      // centreline polyline segment nearest to the cell centre (-1: unknown)
  };
  bool CellIndex(double x, double y, int* ix, int* iy) const;  // world x, y
  Vec2 ToGrid(double x, double y) const { return {gc_ * x + gs_ * y, -gs_ * x + gc_ * y}; }
  Vec2 FromGrid(double u, double v) const { return {gc_ * u - gs_ * v, gs_ * u + gc_ * v}; }
  Aabb GridBounds(const Primitive& p) const;  // bounds in the grid frame (z unchanged)

  const Route* route_;
  const Ground* ground_;
  RoadLayout road_;
  std::vector<WorldObject> objects_;
  std::vector<Primitive> prims_;  // flattened; Primitive::object indexes objects_
  std::vector<uint32_t> cell_prims_;
  std::vector<std::pair<float, float>> cell_z_;  // z range of each cell_prims_ entry (ray prefilter)
  std::vector<Cell> cells_;
  double x0_ = 0, y0_ = 0, cell_ = 4.0;  // grid origin (grid frame) and cell size
  double gc_ = 1.0, gs_ = 0.0;           // cos / sin of the grid frame's rotation from the world frame
  int nx_ = 0, ny_ = 0;
  double top_ = 0.0;
};

}  // namespace hdmap::tools::sim
