// hdmapctl import kitti | sequence | autoware: existing recordings → drive logs, an Autoware point
// cloud map → a map directory. The work is in tools/import (hdmap_import); usage in docs/cli.md.
#include <cmath>
#include <iostream>
#include <memory>
#include <sstream>

#include "cli_common.hpp"
#include "hdmap/tools/import/autoware.hpp"
#include "hdmap/tools/import/importers.hpp"

namespace hdmap::cli {
namespace {

struct LogFlags {
  tools::ImportLogOptions log;
  bool no_sync = false;
  void Add(CLI::App* cmd) {
    cmd->add_option("--log-id", log.log_id, "log id (default: the output file name without extension)");
    cmd->add_option("--vehicle-id", log.vehicle_id, "vehicle id");
    cmd->add_option("--map-id", log.map_id, "the map this drive is meant to update");
    cmd->add_option("--sensor-id", log.sensor_id, "LiDAR sensor id")->capture_default_str();
    cmd->add_option("--sensor-model", log.sensor_model, "LiDAR model text");
    cmd->add_option("--start-time-ns", log.start_time_ns,
                    "base of relative or missing timestamps (ns since the Unix epoch)")
        ->capture_default_str();
    cmd->add_option("--rate-hz", log.rate_hz, "scan rate; frame spacing without timestamps")->capture_default_str();
    cmd->add_option("--frames", log.max_frames, "import at most N scans (-1 = all)")->capture_default_str();
    cmd->add_flag("--overwrite", log.overwrite, "replace an existing log file");
    cmd->add_flag("--no-sync", no_sync, "do not fsync the log (throwaway logs)");
    cmd->add_option("--point-times", point_times,
                    "per-point times for deskewing: auto (KITTI raw: azimuth; sequences: the clouds' time field), "
                    "azimuth (a spinning LiDAR's sweep over 1/rate-hz) or none")
        ->check(CLI::IsMember({"auto", "azimuth", "none"}))
        ->capture_default_str();
  }
  std::string point_times = "auto";
  // The options as the importers take them.
  tools::ImportLogOptions Options() const {
    tools::ImportLogOptions o = log;
    o.sync = !no_sync;
    o.point_times = point_times == "azimuth" ? tools::PointTimes::kAzimuth
                    : point_times == "none"  ? tools::PointTimes::kNone
                                             : tools::PointTimes::kAuto;
    return o;
  }
};

Result<core::Pose> ParseXyzRpyDeg(const std::string& s, const std::string& flag) {
  std::istringstream in(s);
  std::vector<double> v;
  std::string tok;
  while (in >> tok) {
    try {
      size_t used = 0;
      v.push_back(std::stod(tok, &used));
      if (used != tok.size() || !std::isfinite(v.back())) throw std::invalid_argument(tok);
    } catch (const std::exception&) {
      return Status::InvalidArgument(flag + ": not a finite number: '" + tok + "'");
    }
  }
  if (v.size() != 6) return Status::InvalidArgument(flag + " takes 6 numbers: \"x y z roll pitch yaw\" (m, deg)");
  const double d = M_PI / 180.0;
  return core::PoseFromXyzRpy(v[0], v[1], v[2], v[3] * d, v[4] * d, v[5] * d);
}

int Report(const Result<tools::ImportSummary>& r, const GlobalOptions& g) {
  if (!r.ok()) {
    if (r.status().code() == StatusCode::kAlreadyExists) {
      return UsageError(r.status().message() + ": pass --overwrite to replace it");
    }
    return Fail(r.status());
  }
  const tools::ImportSummary& s = *r;
  if (g.json) {
    PrintJson({{"log", s.log_path},
               {"layout", s.layout},
               {"frames", s.frames},
               {"points", s.points},
               {"dropped_points", s.dropped_points},
               {"first_timestamp_ns", s.first_timestamp_ns},
               {"last_timestamp_ns", s.last_timestamp_ns},
               {"local_frame", s.local_frame},
               {"point_times", s.point_times},
               {"intensity", s.intensity},
               {"rings", s.rings},
               {"notes", s.notes}});
  } else {
    std::cout << "wrote " << s.log_path << " (" << s.layout << "): " << s.frames << " frames, " << s.points
              << " points";
    if (s.dropped_points) std::cout << " (" << s.dropped_points << " non-finite dropped)";
    std::cout << "\n";
    if (!s.local_frame.empty()) std::cout << "poses in local frame " << s.local_frame << "\n";
    std::cout << "per-point times: " << s.point_times << (s.intensity ? "; intensity" : "")
              << (s.rings ? "; rings" : "") << "\n";
    for (const auto& n : s.notes) std::cout << "note: " << n << "\n";
  }
  return kExitOk;
}

struct KittiFlags {
  tools::KittiImportOptions o;
  std::string out;
  LogFlags log;
};

struct SequenceFlags {
  tools::SequenceImportOptions o;
  std::string out, format = "tum", bin_fields = "auto", poses_of = "sensor", extrinsics;
  LogFlags log;
};

struct AutowareFlags {
  tools::AutowareImportOptions o;
  std::string map, out;
  std::vector<double> resolutions = {2.0, 1.0};
  bool no_sync = false;
};

int RunSequence(SequenceFlags& f, const GlobalOptions& g) {
  auto format = tools::ParsePoseFormat(f.format);
  if (!format.ok() || *format == tools::PoseFormat::kKitti) return UsageError("--format must be tum or csv");
  f.o.format = *format;
  if (f.bin_fields == "auto")
    f.o.bin_fields = tools::BinFields::kAuto;
  else if (f.bin_fields == "xyz")
    f.o.bin_fields = tools::BinFields::kXyz;
  else if (f.bin_fields == "xyzi")
    f.o.bin_fields = tools::BinFields::kXyzi;
  else
    return UsageError("--bin-fields must be auto, xyz or xyzi");
  if (f.poses_of != "sensor" && f.poses_of != "vehicle") return UsageError("--poses-of must be sensor or vehicle");
  f.o.poses_are_sensor = f.poses_of == "sensor";
  if (!f.extrinsics.empty()) {
    auto T = ParseXyzRpyDeg(f.extrinsics, "--extrinsics");
    if (!T.ok()) return UsageError(T.status().message());
    f.o.T_vehicle_sensor = *T;
  }
  f.o.log = f.log.Options();
  return Report(tools::ImportSequence(f.o, f.out), g);
}

int RunAutoware(AutowareFlags& f, const GlobalOptions& g) {
  f.o.tiles.ndt_resolutions = f.resolutions;
  f.o.sync = !f.no_sync;
  auto r = tools::ImportAutowareMap(f.map, f.out, f.o);
  if (!r.ok()) {
    if (r.status().code() == StatusCode::kAlreadyExists) {
      return UsageError(r.status().message() + ": pass --overwrite to replace it");
    }
    return Fail(r.status());
  }
  const tools::AutowareImportSummary& s = *r;
  if (g.json) {
    PrintJson({{"map_dir", f.out},
               {"metadata", s.metadata_path},
               {"pcd_dir", s.pcd_dir},
               {"files", s.files},
               {"points", s.points},
               {"points_inserted", s.points_inserted},
               {"points_outside_cells", s.points_outside_cells},
               {"unlisted_files", s.unlisted_files},
               {"tiles", s.tiles},
               {"resolutions", f.o.tiles.ndt_resolutions},
               {"cells_per_layer", s.cells_per_layer},
               {"peak_resident_tiles", s.peak_resident_tiles},
               {"time_ms", s.seconds * 1e3}});
  } else {
    std::cout << "imported " << s.files << " PCD files (" << s.points << " points) from " << s.pcd_dir << " into "
              << f.out << ": " << s.tiles << " tiles, cells per layer";
    for (size_t i = 0; i < s.cells_per_layer.size(); ++i) {
      std::cout << " " << f.o.tiles.ndt_resolutions[i] << " m: " << s.cells_per_layer[i];
    }
    std::cout << "\n";
    if (s.points_outside_cells) {
      std::cout << "note: " << s.points_outside_cells << " points lie outside their file's metadata cell\n";
    }
    if (s.unlisted_files) std::cout << "note: " << s.unlisted_files << " PCD files not in the metadata were skipped\n";
  }
  return kExitOk;
}

}  // namespace

void AddImportCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto* imp = app.add_subcommand("import", "convert recordings into drive logs, Autoware maps into map directories");
  imp->require_subcommand(1);

  auto k = std::make_shared<KittiFlags>();
  auto* kc = imp->add_subcommand("kitti", "KITTI raw (velodyne + oxts) or odometry (velodyne + poses) → drive log");
  kc->add_option("--velodyne", k->o.velodyne_dir, "velodyne_points[/data] (raw) or sequences/NN/velodyne (odometry)")
      ->required();
  auto* oxts = kc->add_option("--oxts", k->o.oxts_dir, "oxts[/data] folder (raw layout)");
  auto* poses = kc->add_option("--poses", k->o.poses_file, "poses/NN.txt (odometry layout)");
  oxts->excludes(poses);
  kc->add_option("--calib", k->o.calib_file,
                 "calib_imu_to_velo.txt (raw) or calib.txt (odometry); default: found beside the data");
  kc->add_option("--timestamps", k->o.timestamps_file, "timestamps file (default: found beside the data)");
  kc->add_option("--out", k->out, "output drive log (.hdlog)")->required();
  k->log.Add(kc);
  kc->callback([k, &g, exit_code] {
    if (k->o.oxts_dir.empty() && k->o.poses_file.empty()) {
      *exit_code = UsageError("import kitti needs --oxts DIR (raw layout) or --poses FILE (odometry layout)");
      return;
    }
    k->o.log = k->log.Options();
    *exit_code = Report(tools::ImportKitti(k->o, k->out), g);
  });

  auto s = std::make_shared<SequenceFlags>();
  auto* sc = imp->add_subcommand("sequence", "a folder of PCD/PLY/.bin clouds + a TUM or CSV pose file → drive log");
  sc->add_option("--clouds", s->o.clouds_dir, "folder of .pcd/.ply/.bin clouds (natural name order)")->required();
  sc->add_option("--poses", s->o.poses_file, "pose file, one pose per cloud")->required();
  sc->add_option("--format", s->format, "pose file format: tum or csv")->capture_default_str();
  sc->add_option("--out", s->out, "output drive log (.hdlog)")->required();
  sc->add_option("--bin-fields", s->bin_fields, ".bin layout: auto, xyz (12-byte) or xyzi (16-byte)")
      ->capture_default_str();
  sc->add_option("--poses-of", s->poses_of, "the poses are of the sensor or the vehicle")->capture_default_str();
  sc->add_option("--extrinsics", s->extrinsics, "T_vehicle_sensor \"x y z roll pitch yaw\" (m, deg; default identity)");
  sc->add_option("--local-frame", s->o.local_frame, "name of the poses' frame (default sequence:<pose file>)");
  s->log.Add(sc);
  sc->callback([s, &g, exit_code] { *exit_code = RunSequence(*s, g); });

  auto a = std::make_shared<AutowareFlags>();
  auto* ac = imp->add_subcommand("autoware", "an Autoware point cloud map folder → a map directory (NDT tiles)");
  ac->add_option("--map", a->map, "Autoware map folder (map_projector_info.yaml, pointcloud_map_metadata.yaml, PCDs)")
      ->required();
  ac->add_option("--out", a->out, "output map directory")->required();
  ac->add_option("--map-id", a->o.map_id, "map id (default: the folder name)");
  ac->add_option("--tile-size", a->o.tiles.tile_size, "tile edge (m)")->capture_default_str();
  ac->add_option("--resolutions", a->resolutions, "NDT layer resolutions (m), coarse first")->capture_default_str();
  ac->add_option("--evidence-resolution", a->o.tiles.evidence_resolution, "evidence layer resolution (m)")
      ->capture_default_str();
  ac->add_option("--voxel", a->o.voxel_m, "downsample each PCD before insertion (m, 0 = none)")->capture_default_str();
  ac->add_option("--max-tiles", a->o.max_resident_tiles, "tiles kept in memory")->capture_default_str();
  ac->add_option("--job-id", a->o.job_id, "provenance recorded in the tiles")->capture_default_str();
  ac->add_flag("--overwrite", a->o.overwrite, "replace an existing map directory");
  ac->add_flag("--no-sync", a->no_sync, "do not fsync (throwaway maps)");
  ac->callback([a, &g, exit_code] { *exit_code = RunAutoware(*a, g); });
}

}  // namespace hdmap::cli
