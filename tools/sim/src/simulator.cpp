// The drive simulator: world construction, the per-frame LiDAR sweep, GNSS/INS (simulator.hpp).
#include "hdmap/tools/sim/simulator.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>

#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/version.hpp"

namespace hdmap::tools::sim {
namespace {

static_assert(std::endian::native == std::endian::little, "LidarPoints are packed as little-endian float32");

// Purposes of the per-ray hashes.
enum Purpose : uint64_t { kDropout = 1, kNoise1, kNoise2 };
constexpr uint64_t kOdometryStream = 0x0D0;

struct RaySlot {
  float x, y, z, intensity;
  uint32_t object;
  uint8_t label;  // 0 = no return
};

// An azimuth interval (rad, world frame) around `center`, or every azimuth.
struct Sector {
  double center, half;
  bool all;
  bool Contains(double az) const { return all || std::abs(std::remainder(az - center, 2.0 * M_PI)) <= half; }
};

struct ActiveActor {
  size_t index;
  ActorState a, b;  // exact states at the frame's knots t0 and t0 + period
};

void SetTransform(const core::Pose& T, hdmap::v1::Transform* out) { *out = storage::TransformFromPose(T); }

void SetDiagonal(const Vec3& v, google::protobuf::RepeatedField<double>* out) {
  out->Clear();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) out->Add(r == c ? v[r] : 0.0);
  }
}

bool Finite(double v) { return std::isfinite(v); }

}  // namespace

Result<Scenario> ParseScenario(std::string_view name) {
  Scenario s;
  if (name == "base") return s;
  if (name == "changed") return Scenario{true, false};
  if (name == "dynamic") return Scenario{false, true};
  if (name == "changed+dynamic" || name == "dynamic+changed") return Scenario{true, true};
  return Status::InvalidArgument("unknown scenario '" + std::string(name) +
                                 "' (base, changed, dynamic, changed+dynamic)");
}

std::string ScenarioName(const Scenario& s) {
  if (s.changed && s.dynamic) return "changed+dynamic";
  if (s.changed) return "changed";
  if (s.dynamic) return "dynamic";
  return "base";
}

Status ValidateConfig(const SimConfig& c) {
  auto bad = [](const std::string& what) { return Status::InvalidArgument("sim config: " + what); };
  if (!(c.route.length_m > 0 && c.route.length_m <= 100000)) return bad("route.length_m must be in (0, 100000]");
  if (!(c.route.margin_m >= 0 && c.route.margin_m <= 1000)) return bad("route.margin_m must be in [0, 1000]");
  if (!(c.route.curviness >= 0 && c.route.curviness <= 2)) return bad("route.curviness must be in [0, 2]");
  if (!std::isnan(c.route.heading_rad) && !Finite(c.route.heading_rad)) return bad("route.heading_rad must be finite");
  if (!(c.drive.speed_mps > 0 && c.drive.speed_mps <= 40)) return bad("drive.speed_mps must be in (0, 40]");
  if (!(c.drive.speed_variation_mps >= 0 && c.drive.speed_variation_mps < c.drive.speed_mps))
    return bad("drive.speed_variation_mps must be in [0, speed_mps)");
  if (!(c.drive.speed_period_s > 0)) return bad("drive.speed_period_s must be > 0");
  if (!(std::abs(c.drive.lane_offset_m) <= c.city.road.lane_width_m))
    return bad("drive.lane_offset_m must be on the road");
  if (!Finite(c.drive.pitch_per_accel) || !Finite(c.drive.roll_per_accel))
    return bad("drive body gains must be finite");
  const LidarConfig& l = c.lidar;
  if (l.beams < 1 || l.beams > 256) return bad("lidar.beams must be in [1, 256]");
  if (!(l.rate_hz > 0 && l.rate_hz <= 50)) return bad("lidar.rate_hz must be in (0, 50]");
  if (!(l.azimuth_resolution_deg >= 0.01 && l.azimuth_resolution_deg <= 10))
    return bad("lidar.azimuth_resolution_deg must be in [0.01, 10]");
  const LidarGeometry g = MakeLidarGeometry(l);
  if (!(g.vfov_min >= -M_PI / 2 && g.vfov_max <= M_PI / 2 &&
        (g.vfov_min < g.vfov_max || (l.beams == 1 && g.vfov_min == g.vfov_max))))
    return bad("lidar vertical field of view must satisfy -90 <= min < max <= 90 deg (min = max for 1 beam)");
  if (!(l.range_noise_sigma_m >= 0 && l.range_noise_sigma_m <= 10))
    return bad("lidar.range_noise_sigma_m must be in [0, 10]");
  if (!(l.foliage_extra_sigma_m >= 0 && l.foliage_extra_sigma_m <= 10))
    return bad("lidar.foliage_extra_sigma_m must be in [0, 10]");
  if (!(l.dropout_probability >= 0 && l.dropout_probability < 1))
    return bad("lidar.dropout_probability must be in [0, 1)");
  if (!(l.min_range_m >= 0 && l.max_range_m > l.min_range_m && l.max_range_m <= 1000))
    return bad("lidar ranges must satisfy 0 <= min_range_m < max_range_m <= 1000");
  if (!(l.min_return_power >= 0 && Finite(l.min_return_power))) return bad("lidar.min_return_power must be >= 0");
  if (!(l.intensity_noise_sigma >= 0 && l.intensity_noise_sigma <= 1))
    return bad("lidar.intensity_noise_sigma must be in [0, 1]");
  for (double v : {l.mount_x, l.mount_y, l.mount_z, l.mount_roll, l.mount_pitch, l.mount_yaw}) {
    if (!Finite(v) || std::abs(v) > 100) return bad("lidar mount values must be finite and within 100");
  }
  if (l.sensor_id.empty()) return bad("lidar.sensor_id must not be empty");
  const GnssConfig& gn = c.gnss;
  for (double v : {gn.horizontal_sigma_m, gn.vertical_sigma_m, gn.bias_horizontal_sigma_m, gn.bias_vertical_sigma_m}) {
    if (!(v >= 0 && v <= 1000)) return bad("gnss sigmas must be in [0, 1000]");
  }
  if (!(gn.bias_time_constant_s > 0 && Finite(gn.bias_time_constant_s)))
    return bad("gnss.bias_time_constant_s must be > 0");
  if (gn.fix_type < 0 || gn.fix_type > 4) return bad("gnss.fix_type must be in [0, 4]");
  for (double v : {gn.antenna_x, gn.antenna_y, gn.antenna_z}) {
    if (!Finite(v) || std::abs(v) > 100) return bad("gnss antenna offset must be finite and within 100");
  }
  const AttitudeConfig& at = c.attitude;
  for (double v : {at.roll_sigma_deg, at.pitch_sigma_deg, at.yaw_sigma_deg, at.bias_sigma_deg}) {
    if (!(v >= 0 && v <= 90)) return bad("attitude sigmas must be in [0, 90] deg");
  }
  if (!(at.bias_time_constant_s > 0 && Finite(at.bias_time_constant_s)))
    return bad("attitude.bias_time_constant_s must be > 0");
  const ChangeConfig& ch = c.changes;
  for (double v : {ch.buildings_extended_per_km, ch.buildings_removed_per_km, ch.poles_removed_per_km,
                   ch.signs_removed_per_km, ch.cars_moved_per_km, ch.barriers_added_per_km}) {
    if (!(v >= 0 && v <= 200)) return bad("change rates must be in [0, 200] per km");
  }
  if (!(ch.route_margin_m >= 0 && Finite(ch.route_margin_m))) return bad("changes.route_margin_m must be >= 0");
  const ActorConfig& ac = c.actors;
  if (!(ac.actors_per_km >= 0 && ac.actors_per_km <= 1000)) return bad("actors.actors_per_km must be in [0, 1000]");
  if (!(ac.car_share >= 0 && ac.cyclist_share >= 0 && ac.car_share + ac.cyclist_share <= 1 && ac.crossing_share >= 0 &&
        ac.crossing_share <= 1))
    return bad("actor shares must be in [0, 1] with car_share + cyclist_share <= 1");
  if (!(c.evidence_resolution_m >= 0.05 && c.evidence_resolution_m <= 5))
    return bad("evidence_resolution_m must be in [0.05, 5]");
  if (!(std::abs(c.origin.latitude_deg) <= 89.9)) return bad("origin latitude must be in [-89.9, 89.9] deg");
  if (!(std::abs(c.origin.longitude_deg) <= 180)) return bad("origin longitude must be in [-180, 180] deg");
  if (!(c.origin.height_m >= -1000 && c.origin.height_m <= 9000))
    return bad("origin height must be in [-1000, 9000] m");
  if (c.start_time_ns < 0) return bad("start_time_ns must be >= 0");
  if (!(c.odometry_speed_sigma_mps >= 0 && c.odometry_yaw_rate_sigma_rps >= 0))
    return bad("odometry sigmas must be >= 0");
  if (c.max_frames < -1) return bad("max_frames must be >= -1");
  for (double v : {c.keyframes.every_m, c.keyframes.every_deg, c.keyframes.every_s}) {
    if (!(v >= 0) || !std::isfinite(v)) return bad("keyframes: every_m, every_deg and every_s must be >= 0 and finite");
  }
  if (c.observe_changes_from_base && c.scenario.changed) {
    return bad("observe_changes_from_base is for the base scenario (the changed drive observes its own mask)");
  }
  if (c.threads < 0 || c.threads > 1024) return bad("threads must be in [0, 1024]");
  const CityConfig& ci = c.city;
  if (!(ci.grid_cell_m >= 0.5 && ci.grid_cell_m <= 100)) return bad("city.grid_cell_m must be in [0.5, 100]");
  if (!(ci.parking_slot_m >= 4.5)) return bad("city.parking_slot_m must be >= 4.5");
  if (!(ci.pole_spacing_m >= 3 && ci.sign_spacing_m >= 3 && ci.tree_spacing_m >= 3))
    return bad("city furniture spacings must be >= 3 m");
  if (!(ci.building_frontage_min_m >= 4 && ci.building_frontage_max_m >= ci.building_frontage_min_m &&
        ci.building_depth_min_m >= 2 && ci.building_depth_max_m >= ci.building_depth_min_m &&
        ci.building_height_min_m >= 2 && ci.building_height_max_m >= ci.building_height_min_m &&
        ci.building_gap_min_m >= 0 && ci.building_gap_max_m >= ci.building_gap_min_m))
    return bad("city building ranges must be ordered and positive");
  if (!(ci.ground.undulation_wavelength_m > 0 && ci.ground.undulation_amplitude_m >= 0 &&
        std::abs(ci.ground.slope_x) < 0.3 && std::abs(ci.ground.slope_y) < 0.3))
    return bad("city.ground: wavelength > 0, amplitude >= 0, |slopes| < 0.3");
  return Status::Ok();
}

Simulator::Simulator(const SimConfig& config) : config_(config) {}

Result<std::unique_ptr<Simulator>> Simulator::Create(const SimConfig& config) {
  HDMAP_RETURN_IF_ERROR(ValidateConfig(config));
  std::unique_ptr<Simulator> sim(new Simulator(config));
  const uint64_t seed = config.seed;
  sim->drive_seed_ = config.drive_seed.value_or(seed);
  sim->route_ = std::make_unique<Route>(config.route, seed);
  sim->ground_ = std::make_unique<Ground>(config.city.ground, seed);
  sim->trajectory_ = std::make_unique<Trajectory>(sim->route_.get(), sim->ground_.get(), config.drive);
  CityLayout city = GenerateCity(config.city, *sim->route_, *sim->ground_, seed);
  uint32_t max_id = city.next_id;
  const bool with_changes = config.scenario.changed || config.observe_changes_from_base;
  if (with_changes) {
    ChangedWorld cw = GenerateChanges(city, config.changes, config.city, *sim->route_, *sim->ground_, seed);
    for (const auto& o : cw.objects) max_id = std::max(max_id, o.id + 1);
    sim->changes_ = std::move(cw.changes);
    sim->changed_world_ = std::make_unique<World>(sim->route_.get(), sim->ground_.get(), config.city.road,
                                                  std::move(cw.objects), config.city.grid_cell_m);
  }
  sim->base_world_ = std::make_unique<World>(sim->route_.get(), sim->ground_.get(), config.city.road,
                                             std::move(city.objects), config.city.grid_cell_m);
  if (with_changes) {
    sim->mask_ =
        ComputeChangeMask(*sim->base_world_, *sim->changed_world_, sim->changes_, config.evidence_resolution_m);
  } else {
    sim->mask_.resolution_m = config.evidence_resolution_m;
  }
  // Observing from the base drive: the changed world was needed for the mask only.
  if (!config.scenario.changed) sim->changed_world_.reset();
  sim->lidar_ = MakeLidarGeometry(config.lidar);
  sim->period_ns_ = std::llround(1e9 / config.lidar.rate_hz);
  const double period = sim->period_ns_ * 1e-9;
  std::vector<Actor> actors;
  if (config.scenario.dynamic) {
    actors = GenerateActors(config.actors, sim->world(), *sim->trajectory_, max_id, sim->drive_seed_);
  }
  sim->actors_ = std::make_unique<ActorSet>(sim->route_.get(), sim->ground_.get(), std::move(actors), period);
  sim->geo_.Reset(config.origin.latitude_deg, config.origin.longitude_deg, config.origin.height_m);
  const double duration = sim->trajectory_->Duration();
  uint64_t frames = static_cast<uint64_t>(std::max(1.0, std::floor(duration / period)));
  if (config.max_frames >= 0) frames = std::min<uint64_t>(frames, static_cast<uint64_t>(config.max_frames));
  sim->frames_ = frames;
  return sim;
}

void Simulator::ToGeodetic(const Vec3& w, double* lat, double* lon, double* h, core::Mat3* R_world_enu) const {
  std::vector<double> M(9);
  geo_.Reverse(w.x(), w.y(), w.z(), *lat, *lon, *h, M);
  if (R_world_enu) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) (*R_world_enu)(r, c) = M[3 * r + c];
    }
  }
}

hdmap::v1::DriveLogHeader Simulator::MakeHeader() const {
  hdmap::v1::DriveLogHeader h;
  h.set_format_version(1);
  // Ids allow [A-Za-z0-9_.:-]: "changed+dynamic" becomes "changed-dynamic".
  std::string scen = ScenarioName(config_.scenario);
  std::replace(scen.begin(), scen.end(), '+', '-');
  h.set_log_id(!config_.log_id.empty()
                   ? config_.log_id
                   : "sim-" + scen + "-s" + std::to_string(config_.seed) + "-d" + std::to_string(drive_seed_));
  h.set_vehicle_id(config_.vehicle_id);
  h.set_map_id(!config_.map_id.empty() ? config_.map_id : "sim-map-s" + std::to_string(config_.seed));
  h.set_start_time_ns(config_.start_time_ns);
  auto* s = h.add_sensors();
  s->set_id(config_.lidar.sensor_id);
  s->set_model(!config_.lidar.model.empty() ? config_.lidar.model : "hdmap-sim-" + std::to_string(config_.lidar.beams));
  SetTransform(lidar_.T_vehicle_sensor, s->mutable_t_vehicle_sensor());
  s->set_beams(static_cast<uint32_t>(config_.lidar.beams));
  s->set_rate_hz(config_.lidar.rate_hz);
  core::Pose gnss = core::Pose::Identity();
  gnss.translation() = Vec3(config_.gnss.antenna_x, config_.gnss.antenna_y, config_.gnss.antenna_z);
  SetTransform(gnss, h.mutable_t_vehicle_gnss());
  h.set_lidar_gnss_time_offset_ns(0);
  h.set_source("hdmap-sim " + std::string(hdmap::kVersion) + " scenario=" + scen +
               " seed=" + std::to_string(config_.seed) + " drive_seed=" + std::to_string(drive_seed_) +
               " length_m=" + std::to_string(config_.route.length_m) + " beams=" + std::to_string(config_.lidar.beams));
  if (config_.log_true_poses) h.set_local_frame("sim_world");
  return h;
}

Result<SimSummary> Simulator::Run(const HeaderSink& on_header, const FrameSink& on_frame) const {
  const auto start = std::chrono::steady_clock::now();
  HDMAP_RETURN_IF_ERROR(on_header(MakeHeader()));
  const LidarConfig& lc = config_.lidar;
  const int beams = lc.beams, columns = lidar_.columns;
  const double period = period_ns_ * 1e-9;
  const double dt_col = period / columns;
  const World& world = this->world();
  const core::Pose T_vs = lidar_.T_vehicle_sensor;
  const Vec3 lever(config_.gnss.antenna_x, config_.gnss.antenna_y, config_.gnss.antenna_z);
  const double foliage_sigma =
      std::sqrt(lc.range_noise_sigma_m * lc.range_noise_sigma_m + lc.foliage_extra_sigma_m * lc.foliage_extra_sigma_m);
  GnssErrorModel gnss_model(config_.gnss, drive_seed_);
  AttitudeErrorModel att_model(config_.attitude, drive_seed_);
  Rng odo_rng(drive_seed_, kOdometryStream);
  std::unique_ptr<MaskObserver> observer;
  if (config_.scenario.changed) {
    observer = std::make_unique<MaskObserver>(mask_);
  } else if (config_.observe_changes_from_base) {
    // The worlds' roles swapped: the mask's removed voxels are surface to this drive, its added
    // voxels empty space.
    observer = std::make_unique<MaskObserver>(WithKindsSwapped(mask_));
  }
  tbb::task_arena arena(config_.threads > 0 ? config_.threads : tbb::task_arena::automatic);
  std::vector<RaySlot> slots(static_cast<size_t>(beams) * columns);
  SimSummary summary;
  hdmap::v1::DriveLogFrame frame;
  FrameTruth truth;
  const uint64_t seed = drive_seed_;

  uint64_t written = 0;  // frames written so far: the next frame's index
  std::optional<core::Pose> last_key;
  double last_key_t = 0;
  for (uint64_t k = 0; k < frames_; ++k) {
    const double t0 = static_cast<double>(k) * period;
    const core::Pose T0 = trajectory_->VehiclePose(t0) * T_vs;
    if (config_.keyframes.enabled() && last_key) {
      const KeyframeConfig& kc = config_.keyframes;
      const core::Pose V = trajectory_->VehiclePose(t0);
      const bool key =
          (kc.every_m > 0 && (V.translation() - last_key->translation()).norm() >= kc.every_m) ||
          (kc.every_deg > 0 && core::RotationAngle(V.linear(), last_key->linear()) * 180.0 / M_PI >= kc.every_deg) ||
          (kc.every_s > 0 && t0 - last_key_t >= kc.every_s - 1e-9);
      if (!key) {
        // Skipped: the noise processes run on as in the full-rate log.
        Vec3 bias;
        (void)gnss_model.Next(period, &bias);
        (void)att_model.Next(period);
        (void)odo_rng.Normal(), (void)odo_rng.Normal();
        continue;
      }
    }
    last_key = trajectory_->VehiclePose(t0);
    last_key_t = t0;
    // Actors near the sensor during this sweep, with their states at the sweep's knots.
    std::vector<ActiveActor> active;
    for (size_t i = 0; i < actors_->size(); ++i) {
      const Actor& a = actors_->actors()[i];
      if (t0 + period < a.active_from || t0 > a.active_to) continue;
      ActiveActor aa{i, actors_->ExactState(i, t0), actors_->ExactState(i, t0 + period)};
      if ((aa.a.position - T0.translation()).norm() > lc.max_range_m + a.radius + 30.0) continue;
      active.push_back(aa);
    }
    // Azimuth sectors (world frame, seen from the sensor during this sweep) of the actors and of
    // the change-mask boxes, so each column tests only what it can reach. Margins: the sensor and
    // the actors move during the sweep, and a tilted sensor's rays drift in azimuth with elevation.
    const Vec3 o0 = T0.translation();
    const double ego_move = ((trajectory_->VehiclePose(t0 + period) * T_vs).translation() - o0).norm() + 0.5;
    // A ray at elevation e of a sensor tilted by `tilt` leaves the azimuth of its column's
    // horizontal direction by up to about atan(tan|e| sin(tilt) / cos(tilt)).
    const double tilt = std::acos(std::clamp(T0.linear()(2, 2), -1.0, 1.0)) + 0.01;
    const double e_max = std::min(std::max(std::abs(lidar_.vfov_min), std::abs(lidar_.vfov_max)), 1.4);
    const double drift = tilt < 0.7 ? std::atan(std::tan(e_max) * std::tan(tilt)) + 0.02 : M_PI;
    auto sector = [&](const Vec3& center, double radius) {
      const Vec2 v = center.head<2>() - o0.head<2>();
      const double dist = v.norm(), r = radius + ego_move;
      if (dist <= r + 0.5 || drift >= M_PI / 2) return Sector{0.0, 0.0, true};
      return Sector{std::atan2(v.y(), v.x()), std::asin(r / dist) + drift, false};
    };
    std::vector<Sector> actor_sectors, region_sectors;
    std::vector<uint32_t> regions;
    for (const auto& aa : active) {
      const Actor& a = actors_->actors()[aa.index];
      actor_sectors.push_back(
          sector(aa.a.position + Vec3(0, 0, a.half_height), a.radius + (aa.b.position - aa.a.position).norm()));
    }
    if (observer) {
      regions = observer->RegionsNear(o0, lc.max_range_m + 30.0);
      for (uint32_t ri : regions) {
        const Aabb& box = observer->box(ri);
        region_sectors.push_back(sector(box.Center(), 0.5 * (box.max - box.min).head<2>().norm()));
      }
    }

    auto sweep = [&](const tbb::blocked_range<int>& r) {
      std::vector<ActorState> states(active.size());
      std::vector<size_t> col_actors;
      std::vector<uint32_t> col_regions;
      for (int c = r.begin(); c < r.end(); ++c) {
        const double t = t0 + c * dt_col;
        const core::Pose T = trajectory_->VehiclePose(t) * T_vs;
        const Vec3 o = T.translation();
        const core::Mat3 R = T.linear();
        const Vec3 h = R * Vec3(lidar_.cos_az[c], lidar_.sin_az[c], 0.0);
        const double az = std::atan2(h.y(), h.x());
        col_actors.clear();
        for (size_t j = 0; j < active.size(); ++j) {
          if (!actor_sectors[j].Contains(az)) continue;
          states[j] = ActorSet::Lerp(active[j].a, active[j].b, (t - t0) / period);
          const Actor& a = actors_->actors()[active[j].index];
          states[j].active = t >= a.active_from && t <= a.active_to;
          if (states[j].active) col_actors.push_back(j);
        }
        col_regions.clear();
        for (size_t j = 0; j < regions.size(); ++j) {
          if (region_sectors[j].Contains(az)) col_regions.push_back(regions[j]);
        }
        for (int b = 0; b < beams; ++b) {
          RaySlot& slot = slots[static_cast<size_t>(c) * beams + b];
          slot.label = 0;
          const Vec3 ds = lidar_.Direction(b, c);
          const Vec3 d = R * ds;
          Hit hit;
          const bool any = world.Cast(o, d, lc.max_range_m, &hit);
          double range = any ? hit.range : lc.max_range_m;
          bool dynamic = false;
          uint32_t object = hit.object_id;
          Vec3 normal = hit.normal;
          Material material = hit.material;
          float refl = hit.reflectivity;
          for (size_t j : col_actors) {
            double tt;
            Vec3 n;
            const Primitive* p = nullptr;
            const Actor& a = actors_->actors()[active[j].index];
            if (IntersectActor(a, states[j], o, d, 1e-6, range, &tt, &n, &p)) {
              range = tt;
              dynamic = true;
              object = a.id;
              normal = n;
              material = p->material;
              refl = p->reflectivity;
            }
          }
          if (!any && !dynamic) continue;
          if (range < lc.min_range_m) continue;
          const double cos_inc = std::abs(normal.dot(d));
          const double power = refl * cos_inc * (100.0 / (range * range));
          if (power < lc.min_return_power) continue;
          const uint64_t kb = static_cast<uint64_t>(b), kc = static_cast<uint64_t>(c);
          if (ToUniform(Hash64(seed, k, kb, kc, kDropout)) < lc.dropout_probability) continue;
          const double sigma = material == Material::kFoliage ? foliage_sigma : lc.range_noise_sigma_m;
          // Two independent normals from one Box-Muller pair: range noise and intensity noise.
          double n_range, n_intensity;
          ToNormalPair(Hash64(seed, k, kb, kc, kNoise1), Hash64(seed, k, kb, kc, kNoise2), &n_range, &n_intensity);
          const double measured = range + sigma * n_range;
          if (measured <= 0) continue;
          const double inten =
              std::clamp(refl * (0.35 + 0.65 * cos_inc) + lc.intensity_noise_sigma * n_intensity, 0.0, 1.0);
          const Vec3 p = measured * ds;
          slot.x = static_cast<float>(p.x());
          slot.y = static_cast<float>(p.y());
          slot.z = static_cast<float>(p.z());
          slot.intensity = static_cast<float>(inten);
          slot.object = object;
          slot.label = dynamic ? 2 : 1;
          if (!col_regions.empty()) observer->Observe(o, o + range * d, !dynamic, col_regions);
        }
      }
    };
    arena.execute([&] { tbb::parallel_for(tbb::blocked_range<int>(0, columns, 8), sweep); });

    // Pack in firing order (column-major, beams ascending); the frame starts at its first point.
    size_t n = 0, n_dyn = 0;
    int c0 = -1;
    for (int c = 0; c < columns; ++c) {
      for (int b = 0; b < beams; ++b) {
        const RaySlot& s = slots[static_cast<size_t>(c) * beams + b];
        if (s.label == 0) continue;
        if (c0 < 0) c0 = c;
        ++n;
        n_dyn += s.label == 2;
      }
    }
    if (c0 < 0) c0 = 0;
    frame.Clear();
    truth.point_object.clear();
    truth.point_object.reserve(n);
    std::string* xyzi = frame.mutable_points()->mutable_xyzi();
    std::string* offs = frame.mutable_points()->mutable_time_offsets();
    std::string* labels = frame.mutable_points()->mutable_labels();
    xyzi->resize(n * 16);
    offs->resize(n * 4);
    labels->resize(n);
    size_t i = 0;
    for (int c = 0; c < columns; ++c) {
      const float off = static_cast<float>((c - c0) * dt_col);
      for (int b = 0; b < beams; ++b) {
        const RaySlot& s = slots[static_cast<size_t>(c) * beams + b];
        if (s.label == 0) continue;
        std::memcpy(&(*xyzi)[16 * i], &s.x, 16);
        std::memcpy(&(*offs)[4 * i], &off, 4);
        (*labels)[i] = static_cast<char>(s.label);
        truth.point_object.push_back(s.object);
        ++i;
      }
    }
    const int64_t ts_ns = config_.start_time_ns + static_cast<int64_t>(k) * period_ns_ +
                          std::llround(c0 * (period_ns_ / double(columns)));
    const double tf = static_cast<double>(ts_ns - config_.start_time_ns) * 1e-9;

    // GNSS at the antenna, INS attitude, wheel odometry: all at the frame timestamp.
    const core::Pose T_wv = trajectory_->VehiclePose(tf);
    const Vec3 antenna = T_wv * lever;
    double lat, lon, h;
    core::Mat3 R_world_enu;
    ToGeodetic(antenna, &lat, &lon, &h, &R_world_enu);
    Vec3 bias;
    const Vec3 err = gnss_model.Next(period, &bias);
    double mlat, mlon, mh;
    ToGeodetic(antenna + R_world_enu * err, &mlat, &mlon, &mh);
    auto* g = frame.mutable_gnss();
    g->set_latitude_deg(mlat);
    g->set_longitude_deg(mlon);
    g->set_height_m(mh);
    SetDiagonal(gnss_model.Variance(), g->mutable_position_covariance());
    g->set_fix_type(static_cast<hdmap::v1::GnssFixType>(config_.gnss.fix_type));
    const core::Mat3 R_enu_vehicle = R_world_enu.transpose() * T_wv.linear();
    const Vec3 rpy = RpyFromRotation(R_enu_vehicle);
    const Vec3 att_err = att_model.Next(period);
    const Eigen::Quaterniond q(
        core::RotationFromRpy(rpy.x() + att_err.x(), rpy.y() + att_err.y(), rpy.z() + att_err.z()));
    auto* ins = frame.mutable_ins();
    ins->set_qw(q.w());
    ins->set_qx(q.x());
    ins->set_qy(q.y());
    ins->set_qz(q.z());
    SetDiagonal(att_model.Variance(), ins->mutable_orientation_covariance());
    const double s_now = trajectory_->ArcLength(tf);
    const double speed = trajectory_->Speed(tf) * (1.0 - route_->Curvature(s_now) * config_.drive.lane_offset_m);
    const double yaw_rate = trajectory_->YawRate(tf);
    const double ns1 = odo_rng.Normal(), ns2 = odo_rng.Normal();
    frame.mutable_odometry()->set_speed_mps(speed + config_.odometry_speed_sigma_mps * ns1);
    frame.mutable_odometry()->set_yaw_rate_rps(yaw_rate + config_.odometry_yaw_rate_sigma_rps * ns2);
    frame.set_sensor_id(lc.sensor_id);
    frame.set_timestamp_ns(ts_ns);
    frame.set_index(written);
    if (config_.log_true_poses) SetTransform(T_wv, frame.mutable_t_local_vehicle());

    truth.index = written++;
    truth.timestamp_ns = ts_ns;
    truth.time_s = tf;
    truth.T_world_vehicle = T_wv;
    truth.T_world_sensor = T_wv * T_vs;
    truth.speed_mps = speed;
    truth.yaw_rate_rps = yaw_rate;
    truth.gnss_antenna_world = antenna;
    truth.gnss_error_enu = err;
    truth.gnss_bias_enu = bias;
    truth.attitude_error_rpy = att_err;
    truth.rays = static_cast<uint32_t>(slots.size());
    truth.points = static_cast<uint32_t>(n);
    truth.dynamic_points = static_cast<uint32_t>(n_dyn);
    summary.frames++;
    summary.rays += slots.size();
    summary.points += n;
    summary.dynamic_points += n_dyn;
    HDMAP_RETURN_IF_ERROR(on_frame(frame, truth));
  }
  summary.mask = mask_;
  if (observer) observer->Finish(&summary.mask);
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace hdmap::tools::sim
