/// @file city.hpp
/// @brief Procedural generation of the static urban world along a Route (deterministic per seed).
///
/// Along both sides of the street (RoadLayout cross-section): raised sidewalk slabs (the curb is
/// their road-side face), street lights, traffic signs, trees with noisy crowns, parked cars in
/// the parking lanes (with some no-parking stretches left empty), buildings with recessed facades
/// (two styles: full-height bays, or a ground-floor arcade with pillars under a flush upper
/// facade), and fences across some gaps between buildings. Everything is placed over the route's
/// whole world range [s_begin, s_end] and kept clear of the asphalt, so the driven lane, the bike
/// lanes and the opposite lane are free.
///
/// The same (config, seed, route, ground) gives the same objects, ids and primitives.
#pragma once

#include <cstdint>
#include <vector>

#include "hdmap/tools/sim/rng.hpp"
#include "hdmap/tools/sim/world.hpp"

namespace hdmap::tools::sim {

struct CityConfig {
  RoadLayout road;
  GroundConfig ground;
  double building_frontage_min_m = 12.0, building_frontage_max_m = 34.0;
  double building_depth_min_m = 10.0, building_depth_max_m = 20.0;
  double building_height_min_m = 6.0, building_height_max_m = 24.0;
  double building_gap_min_m = 2.0, building_gap_max_m = 12.0;  ///< between buildings along the street
  double building_setback_max_m = 3.0;                         ///< front face beyond the sidewalk
  double recess_depth_min_m = 0.5, recess_depth_max_m = 1.2;   ///< facade recess depth
  double fence_probability = 0.6;                              ///< a gap of >= 6 m gets a fence with this probability
  double pole_spacing_m = 30.0;                                ///< mean spacing of street lights along each side
  double sign_spacing_m = 45.0;                                ///< mean spacing of traffic signs along each side
  double tree_spacing_m = 14.0;                                ///< mean spacing of trees along each side
  double parking_slot_m = 6.0;                                 ///< parking slot length
  double parked_car_probability = 0.5;                         ///< occupancy of a slot outside no-parking stretches
  double grid_cell_m = 4.0;                                    ///< acceleration grid cell size
};

/// A parking slot: centre arc length, side (+1 left, -1 right of increasing s).
struct ParkingSlot {
  double s = 0.0;
  int side = -1;
  uint32_t car_id = 0;  ///< the parked car's object id, or kNoObject
};
inline constexpr uint32_t kNoObject = 0xFFFFFFFFu;

/// Where a building stands (route coordinates), for the change generator.
struct BuildingSite {
  uint32_t id = 0;
  int side = -1;
  double s_center = 0.0, frontage = 0.0;  ///< along the street (m)
  double front_d = 0.0;                   ///< |d| of the front face at s_center
  double recess = 0.0, depth = 0.0, height = 0.0;
  double gap_before = 0.0, gap_after = 0.0;  ///< free frontage to the neighbours on its side (m)
  double yaw = 0.0;
};

struct CityLayout {
  std::vector<WorldObject> objects;
  std::vector<ParkingSlot> slots;
  std::vector<BuildingSite> buildings;
  uint32_t next_id = 0;  ///< first unused object id
};

CityLayout GenerateCity(const CityConfig& config, const Route& route, const Ground& ground, uint64_t seed);

// Builders shared with the change and actor generators. Local frames: x forward, y left, origin on
// the ground at the object's centre; `yaw` turns the local frame about z.
/// A parked car at route (s, side): in the parking lane, facing that side's traffic direction.
WorldObject MakeParkedCar(uint32_t id, const Route& route, const Ground& ground, const RoadLayout& road, double s,
                          int side, Rng& rng);
/// Car primitives in the car's local frame (length ~4.5 m, height ~1.55 m).
std::vector<Primitive> CarShape(Rng& rng);
/// Places local primitives at world (x, y) on the ground with the given yaw.
std::vector<Primitive> PlaceOnGround(const std::vector<Primitive>& local, const Ground& ground, double x, double y,
                                     double yaw);
/// A road-works barrier: `elements` barrier blocks in a row along the parking lane from s0.
WorldObject MakeBarrier(uint32_t id, const Route& route, const Ground& ground, const RoadLayout& road, double s0,
                        int side, int elements, Rng& rng);
/// A building box (in the building frame: x along the street, y away from the road, z up from the
/// ground at the front centre) placed in the world. `site` gives the frame.
Primitive BuildingBox(const Route& route, const Ground& ground, const BuildingSite& site, double x0, double x1,
                      double y0, double y1, double z1, float reflectivity);

}  // namespace hdmap::tools::sim
