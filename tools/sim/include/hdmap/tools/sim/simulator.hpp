/// @file simulator.hpp
/// @brief hdmap's drive simulator: a procedural street, a vehicle driving it with a spinning LiDAR,
/// GNSS and INS, and the ground truth (poses, changes, per-point static/dynamic labels).
///
/// Frames: the world frame ("sim_world") is a local ENU frame (x east, y north, z up, metres) at
/// the WGS84 origin `SimConfig::origin` (GeographicLib::LocalCartesian: its geodetic conversion is
/// exact, heights are ellipsoidal). Vehicle frame: x forward, y left, z up, origin on the ground
/// below the rear axle. T_a_b maps frame b into frame a.
///
/// Scenarios compose: `changed` drives through the edited world of the same seed (changes.hpp) and
/// carries the change truth; `dynamic` adds moving actors (actors.hpp) and labels every point
/// static (1) or dynamic (2). `base` is the static world for building the base map.
///
/// Seeds: `seed` fixes the world (route, city, changes); `drive_seed` (default: seed) fixes what
/// differs between drives of the same world: sensor noise, GNSS/INS errors, actors.
///
/// Streaming: Run() pushes the DriveLogHeader, then each DriveLogFrame with its FrameTruth, to the
/// sinks; it holds one frame at a time. Determinism: the same config gives bit-identical messages
/// for any thread count (every ray draws its noise from a hash of its (frame, beam, column); the
/// sequential GNSS/INS processes advance once per frame).
///
/// @code
///   SimConfig cfg;
///   cfg.scenario = {.changed = true, .dynamic = true};
///   cfg.route.length_m = 500;
///   HDMAP_ASSIGN_OR_RETURN(auto sim, Simulator::Create(cfg));
///   HDMAP_ASSIGN_OR_RETURN(SimSummary s, sim->Run(
///       [&](const v1::DriveLogHeader& h) { return writer->WriteHeader(h); },
///       [&](const v1::DriveLogFrame& f, const FrameTruth& t) { return writer->WriteFrame(f); }));
/// @endcode
#pragma once

#include <GeographicLib/LocalCartesian.hpp>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "hdmap/core/status.hpp"
#include "hdmap/tools/sim/actors.hpp"
#include "hdmap/tools/sim/changes.hpp"
#include "hdmap/tools/sim/city.hpp"
#include "hdmap/tools/sim/mask.hpp"
#include "hdmap/tools/sim/sensors.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::tools::sim {

struct Scenario {
  bool changed = false;
  bool dynamic = false;
};
/// "base", "changed", "dynamic", "changed+dynamic" (or "dynamic+changed").
Result<Scenario> ParseScenario(std::string_view name);
std::string ScenarioName(const Scenario& scenario);

/// WGS84 origin of the world frame.
struct GeoOrigin {
  double latitude_deg = 48.137154;  ///< default: Munich
  double longitude_deg = 11.576124;
  double height_m = 560.0;  ///< ellipsoidal
};

/// Keyframe output: of the sensor's sweeps only those are written where the vehicle moved at least
/// `every_m`, turned at least `every_deg` or `every_s` passed since the last written one (any
/// threshold reached; 0 disables it; all 0: every sweep). The first sweep is always written.
/// Written frames are indexed 0, 1, … in order; their timestamps, poses and noise are those of
/// the same sweeps in the full-rate log (the GNSS/INS and odometry noise keep running over the
/// skipped sweeps), so a keyframe log is a subset of the full-rate one.
struct KeyframeConfig {
  double every_m = 0.0;
  double every_deg = 0.0;
  double every_s = 0.0;
  bool enabled() const { return every_m > 0 || every_deg > 0 || every_s > 0; }
};

struct SimConfig {
  Scenario scenario;
  uint64_t seed = 1;                   ///< world: route, city, changes
  std::optional<uint64_t> drive_seed;  ///< noise, GNSS/INS, actors (default: seed)
  RouteConfig route;
  CityConfig city;
  DriveConfig drive;
  LidarConfig lidar;
  GnssConfig gnss;
  AttitudeConfig attitude;
  ChangeConfig changes;
  ActorConfig actors;
  double evidence_resolution_m = 0.5;  ///< voxel size of the change mask
  GeoOrigin origin;
  int64_t start_time_ns = 1704067200LL * 1000000000LL;  ///< 2024-01-01T00:00:00Z
  std::string log_id;                                   ///< "" = "sim-<scenario>-s<seed>-d<drive_seed>"
  std::string vehicle_id = "sim-vehicle-1";
  std::string map_id;  ///< "" = "sim-map-s<seed>"
  double odometry_speed_sigma_mps = 0.05;
  double odometry_yaw_rate_sigma_rps = 0.002;
  /// Put the true T_world_vehicle in each frame's T_local_vehicle (header.local_frame "sim_world"),
  /// as a post-processed pose would be: for building base maps from the log alone. Off by default
  /// (an uploaded drive carries only GNSS/INS).
  bool log_true_poses = false;
  /// Base scenario only: also build this seed's changes and their mask (as the changed scenario
  /// would) and count what *this drive of the base world* knew of each mask voxel, with the roles
  /// of the two worlds swapped: for a removed voxel (surface in the base world) the static returns
  /// inside it, for an added voxel (empty in the base world) the rays that crossed it. A voxel the
  /// mapping drive knew nothing of (observations 0) is one a map built from this drive cannot
  /// decide a change at. SimSummary::mask then holds these counts; the drive is unchanged.
  bool observe_changes_from_base = false;
  KeyframeConfig keyframes;
  int64_t max_frames = -1;  ///< stop after this many sweeps (-1: the whole route)
  int threads = 0;          ///< TBB threads for ray casting (0: all cores)
};

/// INVALID_ARGUMENT naming the first bad field.
Status ValidateConfig(const SimConfig& config);

/// Ground truth of one frame (what the truth files record, plus per-point object ids).
struct FrameTruth {
  uint64_t index = 0;
  int64_t timestamp_ns = 0;                             ///< = frame.timestamp_ns (its first point's time)
  double time_s = 0.0;                                  ///< drive time of timestamp_ns (s after start_time_ns)
  core::Pose T_world_vehicle = core::Pose::Identity();  ///< at timestamp_ns
  core::Pose T_world_sensor = core::Pose::Identity();   ///< at timestamp_ns
  double speed_mps = 0.0, yaw_rate_rps = 0.0;           ///< true, of the vehicle origin
  Vec3 gnss_antenna_world = Vec3::Zero();               ///< true antenna position
  Vec3 gnss_error_enu = Vec3::Zero();                   ///< reported minus true (ENU at the fix, m)
  Vec3 gnss_bias_enu = Vec3::Zero();                    ///< the bias part of the error
  Vec3 attitude_error_rpy = Vec3::Zero();               ///< reported minus true roll, pitch, yaw (rad)
  uint32_t rays = 0, points = 0, dynamic_points = 0;
  /// Per point (log order): the object or actor id it hit (kGroundObjectId: terrain).
  std::vector<uint32_t> point_object;
};

using HeaderSink = std::function<Status(const hdmap::v1::DriveLogHeader&)>;
using FrameSink = std::function<Status(const hdmap::v1::DriveLogFrame&, const FrameTruth&)>;

struct SimSummary {
  uint64_t frames = 0, rays = 0, points = 0, dynamic_points = 0;
  double seconds = 0.0;  ///< wall time of Run
  /// The change mask with this drive's observation counts (changed scenario; base scenario with
  /// observe_changes_from_base: the base drive's counts, see there).
  ChangeMask mask;
};

class Simulator {
 public:
  /// Validates the config and builds the route, the world(s), the changes and their mask, and the
  /// actors. INVALID_ARGUMENT for a bad config.
  static Result<std::unique_ptr<Simulator>> Create(const SimConfig& config);

  /// Simulates the drive, pushing the header then every frame. A sink error stops the run and is
  /// returned. Const and re-runnable: each call produces the same messages.
  Result<SimSummary> Run(const HeaderSink& on_header, const FrameSink& on_frame) const;

  /// The header Run() emits.
  hdmap::v1::DriveLogHeader MakeHeader() const;
  /// Number of frames Run() emits.
  uint64_t frame_count() const { return frames_; }
  /// T_world_vehicle / T_world_sensor at drive time t (s after start_time_ns).
  core::Pose VehiclePose(double t) const { return trajectory_->VehiclePose(t); }
  core::Pose SensorPose(double t) const { return trajectory_->VehiclePose(t) * lidar_.T_vehicle_sensor; }
  /// World point -> geodetic (deg, deg, m ellipsoidal); *R_world_enu (optional) rotates the local
  /// ENU frame at that point into the world frame.
  void ToGeodetic(const Vec3& world, double* lat, double* lon, double* h, core::Mat3* R_world_enu = nullptr) const;

  const SimConfig& config() const { return config_; }
  uint64_t drive_seed() const { return drive_seed_; }
  const Route& route() const { return *route_; }
  const Ground& ground() const { return *ground_; }
  const Trajectory& trajectory() const { return *trajectory_; }
  const LidarGeometry& lidar() const { return lidar_; }
  const World& base_world() const { return *base_world_; }
  /// The world driven through: the changed world in the changed scenario, else the base world.
  const World& world() const { return changed_world_ ? *changed_world_ : *base_world_; }
  const std::vector<ChangeRecord>& changes() const { return changes_; }
  /// The change mask before any drive (observations 0; empty in the base scenario unless
  /// observe_changes_from_base).
  const ChangeMask& change_mask() const { return mask_; }
  const ActorSet& actors() const { return *actors_; }

 private:
  explicit Simulator(const SimConfig& config);

  SimConfig config_;
  uint64_t drive_seed_ = 0;
  std::unique_ptr<Route> route_;
  std::unique_ptr<Ground> ground_;
  std::unique_ptr<Trajectory> trajectory_;
  std::unique_ptr<World> base_world_, changed_world_;
  std::vector<ChangeRecord> changes_;
  ChangeMask mask_;
  std::unique_ptr<ActorSet> actors_;
  LidarGeometry lidar_;
  GeographicLib::LocalCartesian geo_;
  uint64_t frames_ = 0;
  int64_t period_ns_ = 100000000;
};

}  // namespace hdmap::tools::sim
