// hdmapctl sim: simulate a drive (tools/sim) into DIR/log.hdlog plus the truth files
// (docs/formats.md, "Simulator truth"; usage in docs/cli.md).
#include <cmath>
#include <iostream>
#include <memory>

#include "cli_common.hpp"
#include "hdmap/tools/sim/output.hpp"

namespace hdmap::cli {
namespace {

struct SimOptions {
  tools::sim::SimConfig cfg;
  std::string scenario = "base", out, gnss_fix = "single";
  uint64_t drive_seed = 0;
  std::vector<double> vfov, mount, origin;
  double heading_deg = NAN;
  double att_sigma_deg = 0.1, yaw_sigma_deg = 0.5;
  double changes_scale = 1.0;
  bool overwrite = false, no_sync = false;
  CLI::Option* drive_seed_opt = nullptr;
};

int Run(SimOptions& o, const GlobalOptions& g) {
  namespace sim = tools::sim;
  sim::SimConfig& c = o.cfg;
  auto scenario = sim::ParseScenario(o.scenario);
  if (!scenario.ok()) return UsageError("--scenario: " + scenario.status().message());
  c.scenario = *scenario;
  if (o.drive_seed_opt->count() > 0) c.drive_seed = o.drive_seed;
  if (!o.vfov.empty()) c.lidar.vfov_min_deg = o.vfov[0], c.lidar.vfov_max_deg = o.vfov[1];
  const double d2r = M_PI / 180.0;
  if (!o.mount.empty()) {
    c.lidar.mount_x = o.mount[0], c.lidar.mount_y = o.mount[1], c.lidar.mount_z = o.mount[2];
    c.lidar.mount_roll = o.mount[3] * d2r, c.lidar.mount_pitch = o.mount[4] * d2r, c.lidar.mount_yaw = o.mount[5] * d2r;
  }
  if (!o.origin.empty()) {
    c.origin.latitude_deg = o.origin[0], c.origin.longitude_deg = o.origin[1], c.origin.height_m = o.origin[2];
  }
  if (!std::isnan(o.heading_deg)) c.route.heading_rad = o.heading_deg * d2r;
  c.attitude.roll_sigma_deg = c.attitude.pitch_sigma_deg = o.att_sigma_deg;
  c.attitude.yaw_sigma_deg = o.yaw_sigma_deg;
  const std::vector<std::pair<std::string, int>> fixes = {
      {"none", 0}, {"single", 1}, {"dgps", 2}, {"rtk-float", 3}, {"rtk-fixed", 4}};
  bool fix_ok = false;
  for (const auto& [name, v] : fixes) {
    if (o.gnss_fix == name) c.gnss.fix_type = v, fix_ok = true;
  }
  if (!fix_ok) return UsageError("--gnss-fix must be none, single, dgps, rtk-float or rtk-fixed");
  if (!(o.changes_scale >= 0 && o.changes_scale <= 50)) return UsageError("--changes-scale must be in [0, 50]");
  for (double* r :
       {&c.changes.buildings_extended_per_km, &c.changes.buildings_removed_per_km, &c.changes.poles_removed_per_km,
        &c.changes.signs_removed_per_km, &c.changes.cars_moved_per_km, &c.changes.barriers_added_per_km}) {
    *r *= o.changes_scale;
  }
  auto created = sim::Simulator::Create(c);
  if (!created.ok()) return Fail(created.status());
  const sim::Simulator& s = **created;
  sim::OutputOptions oo;
  oo.overwrite = o.overwrite;
  oo.sync = !o.no_sync;
  sim::OutputFiles files;
  auto res = sim::RunToDirectory(s, o.out, oo, &files);
  if (!res.ok()) {
    if (res.status().code() == StatusCode::kAlreadyExists) {
      return UsageError(res.status().message() + ": pass --overwrite to replace it");
    }
    return Fail(res.status());
  }
  const sim::SimSummary& r = *res;
  const double pps = r.seconds > 0 ? static_cast<double>(r.points) / r.seconds : 0.0;
  nlohmann::json truth = {{"trajectory_vehicle", files.trajectory_vehicle},
                          {"trajectory_sensor", files.trajectory_sensor},
                          {"frames", files.frames_csv},
                          {"world", files.world_json},
                          {"map_projector_info", files.projector_yaml}};
  if (!files.changes_json.empty()) truth["changes"] = files.changes_json, truth["change_mask"] = files.change_mask_csv;
  if (!files.actors_csv.empty()) truth["actors"] = files.actors_csv;
  if (g.json) {
    PrintJson({{"log", files.log},
               {"scenario", sim::ScenarioName(c.scenario)},
               {"seed", c.seed},
               {"drive_seed", s.drive_seed()},
               {"frames", r.frames},
               {"rays", r.rays},
               {"points", r.points},
               {"dynamic_points", r.dynamic_points},
               {"changes", s.changes().size()},
               {"mask_voxels", r.mask.voxels.size()},
               {"actors", s.actors().size()},
               {"time_ms", r.seconds * 1e3},
               {"points_per_s", pps},
               {"truth", truth}});
  } else {
    std::cout << "wrote " << files.log << ": " << r.frames << " frames, " << r.points << " points (" << r.dynamic_points
              << " dynamic), scenario " << sim::ScenarioName(c.scenario) << ", seed " << c.seed << ", drive seed "
              << s.drive_seed() << "\n";
    std::cout << "simulated in " << r.seconds << " s (" << pps / 1e6 << " M points/s, " << r.rays / r.seconds / 1e6
              << " M rays/s)\n";
    if (c.scenario.changed) {
      std::cout << s.changes().size() << " changes, " << r.mask.voxels.size() << " mask voxels: " << files.changes_json
                << ", " << files.change_mask_csv << "\n";
    }
    if (c.scenario.dynamic) std::cout << s.actors().size() << " actors: " << files.actors_csv << "\n";
    std::cout << "truth: " << files.trajectory_vehicle << ", " << files.trajectory_sensor << ", " << files.frames_csv
              << ", " << files.world_json << ", " << files.projector_yaml << "\n";
  }
  return kExitOk;
}

}  // namespace

void AddSimCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto o = std::make_shared<SimOptions>();
  tools::sim::SimConfig& c = o->cfg;
  auto* cmd = app.add_subcommand("sim", "simulate a drive (LiDAR, GNSS, INS) with ground truth into a directory");
  cmd->add_option("--scenario", o->scenario, "base, changed, dynamic or changed+dynamic")->capture_default_str();
  cmd->add_option("--seed", c.seed, "world seed (route, city, changes)")->capture_default_str();
  o->drive_seed_opt = cmd->add_option("--drive-seed", o->drive_seed, "noise/actor seed (default: --seed)");
  cmd->add_option("--length-m", c.route.length_m, "driven route length (m)")->capture_default_str();
  cmd->add_option("--beams", c.lidar.beams, "LiDAR beams (16, 32, 64, 128 have FOV presets)")->capture_default_str();
  cmd->add_option("--out", o->out, "output directory (log.hdlog + truth files)")->required();
  cmd->add_option("--speed-mps", c.drive.speed_mps, "mean vehicle speed (m/s)")->capture_default_str();
  cmd->add_option("--curviness", c.route.curviness, "route curviness (0 = straight, <= 2)")->capture_default_str();
  cmd->add_option("--heading-deg", o->heading_deg, "mean street heading (deg from east; default from the seed)");
  cmd->add_option("--rate-hz", c.lidar.rate_hz, "LiDAR sweep rate (Hz)")->capture_default_str();
  cmd->add_option("--azimuth-res-deg", c.lidar.azimuth_resolution_deg, "LiDAR azimuth resolution (deg)")
      ->capture_default_str();
  cmd->add_option("--vfov-deg", o->vfov, "vertical FOV MIN MAX (deg; default: the beams' preset)")->expected(2);
  cmd->add_option("--range-noise-m", c.lidar.range_noise_sigma_m, "range noise sigma (m)")->capture_default_str();
  cmd->add_option("--dropout", c.lidar.dropout_probability, "per-ray dropout probability")->capture_default_str();
  cmd->add_option("--max-range-m", c.lidar.max_range_m, "LiDAR max range (m)")->capture_default_str();
  cmd->add_option("--mount", o->mount, "T_vehicle_sensor as X Y Z ROLL PITCH YAW (m, deg)")->expected(6);
  cmd->add_option("--gnss-sigma-m", c.gnss.horizontal_sigma_m, "GNSS horizontal white noise sigma (m)")
      ->capture_default_str();
  cmd->add_option("--gnss-vertical-sigma-m", c.gnss.vertical_sigma_m, "GNSS vertical white noise sigma (m)")
      ->capture_default_str();
  cmd->add_option("--gnss-bias-sigma-m", c.gnss.bias_horizontal_sigma_m, "GNSS horizontal bias sigma (m)")
      ->capture_default_str();
  cmd->add_option("--gnss-vertical-bias-sigma-m", c.gnss.bias_vertical_sigma_m, "GNSS vertical bias sigma (m)")
      ->capture_default_str();
  cmd->add_option("--gnss-bias-tau-s", c.gnss.bias_time_constant_s, "GNSS bias time constant (s)")
      ->capture_default_str();
  cmd->add_option("--gnss-fix", o->gnss_fix, "reported fix type: none, single, dgps, rtk-float, rtk-fixed")
      ->capture_default_str();
  cmd->add_option("--att-sigma-deg", o->att_sigma_deg, "INS roll/pitch noise sigma (deg)")->capture_default_str();
  cmd->add_option("--yaw-sigma-deg", o->yaw_sigma_deg, "INS yaw noise sigma (deg)")->capture_default_str();
  cmd->add_option("--actors-per-km", c.actors.actors_per_km, "dynamic actors per km (dynamic scenarios)")
      ->capture_default_str();
  cmd->add_option("--buildings-extended-per-km", c.changes.buildings_extended_per_km, "change rate (changed scenarios)")
      ->capture_default_str();
  cmd->add_option("--buildings-removed-per-km", c.changes.buildings_removed_per_km, "change rate")
      ->capture_default_str();
  cmd->add_option("--poles-removed-per-km", c.changes.poles_removed_per_km, "change rate")->capture_default_str();
  cmd->add_option("--signs-removed-per-km", c.changes.signs_removed_per_km, "change rate")->capture_default_str();
  cmd->add_option("--cars-moved-per-km", c.changes.cars_moved_per_km, "change rate")->capture_default_str();
  cmd->add_option("--barriers-added-per-km", c.changes.barriers_added_per_km, "change rate")->capture_default_str();
  cmd->add_option("--changes-scale", o->changes_scale, "multiplies every change rate")->capture_default_str();
  cmd->add_option("--evidence-res-m", c.evidence_resolution_m, "change mask voxel size (m)")->capture_default_str();
  cmd->add_option("--origin", o->origin, "world origin LAT LON HEIGHT (deg, deg, m ellipsoidal)")->expected(3);
  cmd->add_option("--start-time-ns", c.start_time_ns, "drive start (ns since the Unix epoch)")->capture_default_str();
  cmd->add_option("--log-id", c.log_id, "log id (default sim-<scenario>-s<seed>-d<drive seed>)");
  cmd->add_option("--vehicle-id", c.vehicle_id, "vehicle id")->capture_default_str();
  cmd->add_option("--map-id", c.map_id, "map id (default sim-map-s<seed>)");
  cmd->add_flag("--log-poses", c.log_true_poses, "store the true vehicle pose in each frame (T_local_vehicle)");
  cmd->add_option("--frames", c.max_frames, "stop after N sweeps (-1 = the whole route)")->capture_default_str();
  cmd->add_option("--keyframes-m", c.keyframes.every_m,
                  "write a keyframe log: a frame each time the vehicle moved this far (m; 0: every sweep)");
  cmd->add_option("--keyframes-deg", c.keyframes.every_deg, "... or turned this much (deg)");
  cmd->add_option("--keyframes-s", c.keyframes.every_s, "... or this much time passed (s)");
  cmd->add_option("--threads", c.threads, "ray-casting threads (0 = all cores)")->capture_default_str();
  cmd->add_flag("--overwrite", o->overwrite, "replace an existing DIR/log.hdlog");
  cmd->add_flag("--no-sync", o->no_sync, "do not fsync the log (throwaway logs)");
  cmd->callback([o, &g, exit_code] { *exit_code = Run(*o, g); });
}

}  // namespace hdmap::cli
