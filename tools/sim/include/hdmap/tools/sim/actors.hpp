/// @file actors.hpp
/// @brief Dynamic actors of the `dynamic` scenario: cars, cyclists and pedestrians moving along
/// and across the street while the ego vehicle drives by.
///
/// Each actor follows waypoints (t, s, d) in route coordinates, linear between them and
/// extrapolated beyond, and is upright (yaw = its direction of motion, or of its last motion
/// while it stands). Kinds and motions (each encounter placed at a random arc length s_e of the
/// driven route, timed on the ego's passage there):
/// - oncoming cars in the opposite lane, 8-14 m/s;
/// - lead cars in the ego lane ahead: they appear ~90 m ahead, the gap closes to 15-30 m, holds,
///   and opens again (they never come closer than 15 m);
/// - cyclists in both bike lanes (4-7 m/s), overtaken or met;
/// - pedestrians walking along the sidewalks, and pedestrians crossing the street where the
///   crossing is free of parked cars and barriers, clearing the ego lane >= 1.5 s before the ego
///   arrives or entering it >= 1 s after it passed.
///
/// Poses: `State(t)` interpolates linearly between the exact route-based states at the knots
/// t = k * knot_period (the LiDAR frame period), which is what the simulator ray-casts; the
/// truth uses the same function. Immutable and thread-safe.
#pragma once

#include <cstdint>
#include <vector>

#include "hdmap/tools/sim/route.hpp"
#include "hdmap/tools/sim/world.hpp"

namespace hdmap::tools::sim {

struct ActorConfig {
  double actors_per_km = 20.0;  ///< number of actors per km of route (>= 0)
  double car_share = 0.35;      ///< oncoming and lead cars
  double cyclist_share = 0.2;   ///< cyclists; the rest are pedestrians
  double crossing_share = 0.4;  ///< of the pedestrians: those crossing the street
};

struct ActorWaypoint {
  double t = 0.0;  ///< s after the drive start
  double s = 0.0, d = 0.0;
};

struct Actor {
  uint32_t id = 0;  ///< unique, above every static object id
  ObjectKind kind = ObjectKind::kCar;
  std::vector<Primitive> shape;                    ///< in the actor frame: x forward, y left, origin on the ground
  std::vector<ActorWaypoint> path;                 ///< sorted by t, at least two
  double active_from = -1e300, active_to = 1e300;  ///< the actor exists only in this time window
  double radius = 0.0;                             ///< bounding radius of the shape around (0, 0, half height)
  double half_height = 0.0;
};

/// Position (world) and heading of an actor.
struct ActorState {
  Vec3 position = Vec3::Zero();  ///< origin of the actor frame (on the ground)
  double yaw = 0.0;
  double cos_yaw = 1.0, sin_yaw = 0.0;  ///< of yaw (filled by ExactState, State and Lerp)
  bool active = false;
};

class ActorSet {
 public:
  ActorSet(const Route* route, const Ground* ground, std::vector<Actor> actors, double knot_period_s);

  /// Exact state at time t (route geometry evaluated at t).
  ActorState ExactState(size_t i, double t) const;
  /// The state used for ray casting: linear between the exact states at the knots around t.
  ActorState State(size_t i, double t) const;
  /// Interpolation between two knot states (what State does; exposed for the simulator's per-frame cache).
  static ActorState Lerp(const ActorState& a, const ActorState& b, double w);
  double knot_period() const { return period_; }
  const std::vector<Actor>& actors() const { return actors_; }
  size_t size() const { return actors_.size(); }

 private:
  const Route* route_;
  const Ground* ground_;
  std::vector<Actor> actors_;
  double period_;
};

/// Generates the actors for a drive through `world` (used for clearance checks) along
/// `trajectory`. Deterministic per (config, seed, world, trajectory). `first_id`: the first actor id.
std::vector<Actor> GenerateActors(const ActorConfig& config, const World& world, const Trajectory& trajectory,
                                  uint32_t first_id, uint64_t seed);

/// Nearest entry of a ray into an actor in state `st`, t in (t_min, t_max).
bool IntersectActor(const Actor& actor, const ActorState& st, const Vec3& origin, const Vec3& dir, double t_min,
                    double t_max, double* t, Vec3* normal, const Primitive** prim);

/// True if world point p lies within `tolerance` of the actor's solid (inside it dilated).
bool NearActor(const Actor& actor, const ActorState& st, const Vec3& p, double tolerance);

}  // namespace hdmap::tools::sim
