// Drive log + truth files of a simulated drive (output.hpp; formats in docs/formats.md).
#include "hdmap/tools/sim/output.hpp"

#include <cerrno>
#include <cinttypes>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "hdmap/storage/log/log_writer.hpp"
#include "hdmap/version.hpp"

namespace hdmap::tools::sim {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr const char* kFiles[] = {"trajectory_vehicle.tum", "trajectory_sensor.tum", "frames.csv", "actors.csv"};

json Vec(const Vec3& v) { return json::array({v.x(), v.y(), v.z()}); }

json Matrix(const core::Pose& T) {
  json rows = json::array();
  for (int r = 0; r < 4; ++r) {
    json row = json::array();
    for (int c = 0; c < 4; ++c) row.push_back(T.matrix()(r, c));
    rows.push_back(row);
  }
  return rows;
}

json Box(const OrientedBox& b) { return {{"center", Vec(b.center)}, {"size", Vec(2.0 * b.half)}, {"yaw_rad", b.yaw}}; }

json Bounds(const Aabb& b) {
  if (b.Empty()) return nullptr;
  return {{"min", Vec(b.min)}, {"max", Vec(b.max)}};
}

void PrintTum(std::FILE* f, int64_t ts_ns, const core::Pose& T) {
  Eigen::Quaterniond q(T.linear());
  q.normalize();
  if (q.w() < 0) q.coeffs() *= -1.0;
  const Vec3& p = T.translation();
  std::fprintf(f, "%" PRId64 ".%09" PRId64 " %.6f %.6f %.6f %.9f %.9f %.9f %.9f\n", ts_ns / 1000000000,
               ts_ns % 1000000000, p.x(), p.y(), p.z(), q.x(), q.y(), q.z(), q.w());
}

Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) return Status::Internal("cannot write " + path + ": " + std::strerror(errno));
  return Status::Ok();
}

}  // namespace

Result<std::unique_ptr<TruthWriter>> TruthWriter::Open(const Simulator& sim, const std::string& dir) {
  std::unique_ptr<TruthWriter> w(new TruthWriter(sim, dir));
  HDMAP_RETURN_IF_ERROR(w->OpenStream(kFiles[0], &w->tum_vehicle_));
  HDMAP_RETURN_IF_ERROR(w->OpenStream(kFiles[1], &w->tum_sensor_));
  HDMAP_RETURN_IF_ERROR(w->OpenStream(kFiles[2], &w->frames_));
  const char* tum_header = "# timestamp_s x y z qx qy qz qw; frame sim_world (local ENU at the origin in world.json)\n";
  std::fprintf(w->tum_vehicle_, "# T_world_vehicle %s", tum_header);
  std::fprintf(w->tum_sensor_, "# T_world_sensor %s", tum_header);
  std::fprintf(w->frames_,
               "index,timestamp_ns,time_s,points,dynamic_points,speed_mps,yaw_rate_rps,antenna_x,antenna_y,antenna_z,"
               "gnss_err_e,gnss_err_n,gnss_err_u,gnss_bias_e,gnss_bias_n,gnss_bias_u,att_err_roll,att_err_pitch,"
               "att_err_yaw\n");
  if (sim.config().scenario.dynamic) {
    HDMAP_RETURN_IF_ERROR(w->OpenStream(kFiles[3], &w->actors_));
    std::fprintf(w->actors_, "frame,timestamp_ns,actor_id,kind,x,y,z,yaw\n");
  }
  return w;
}

Status TruthWriter::OpenStream(const std::string& name, std::FILE** f) {
  const std::string tmp = (fs::path(dir_) / (name + ".tmp")).string();
  *f = std::fopen(tmp.c_str(), "wb");
  if (*f == nullptr) return Status::Internal("cannot create " + tmp + ": " + std::strerror(errno));
  temp_names_.push_back(name);
  return Status::Ok();
}

TruthWriter::~TruthWriter() {
  for (std::FILE* f : {tum_vehicle_, tum_sensor_, frames_, actors_}) {
    if (f) std::fclose(f);
  }
  std::error_code ec;
  for (const auto& name : temp_names_) fs::remove(fs::path(dir_) / (name + ".tmp"), ec);
}

Status TruthWriter::AddFrame(const FrameTruth& t) {
  PrintTum(tum_vehicle_, t.timestamp_ns, t.T_world_vehicle);
  PrintTum(tum_sensor_, t.timestamp_ns, t.T_world_sensor);
  const Vec3& a = t.gnss_antenna_world;
  std::fprintf(
      frames_,
      "%" PRIu64 ",%" PRId64 ",%.9f,%u,%u,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.9f,%.9f,%.9f\n",
      t.index, t.timestamp_ns, t.time_s, t.points, t.dynamic_points, t.speed_mps, t.yaw_rate_rps, a.x(), a.y(), a.z(),
      t.gnss_error_enu.x(), t.gnss_error_enu.y(), t.gnss_error_enu.z(), t.gnss_bias_enu.x(), t.gnss_bias_enu.y(),
      t.gnss_bias_enu.z(), t.attitude_error_rpy.x(), t.attitude_error_rpy.y(), t.attitude_error_rpy.z());
  if (actors_) {
    const ActorSet& actors = sim_.actors();
    const double range = sim_.config().lidar.max_range_m;
    for (size_t i = 0; i < actors.size(); ++i) {
      const ActorState st = actors.State(i, t.time_s);
      if (!st.active || (st.position - t.T_world_sensor.translation()).norm() > range) continue;
      const Actor& a = actors.actors()[i];
      std::fprintf(actors_, "%" PRIu64 ",%" PRId64 ",%u,%s,%.6f,%.6f,%.6f,%.9f\n", t.index, t.timestamp_ns, a.id,
                   std::string(ObjectKindName(a.kind)).c_str(), st.position.x(), st.position.y(), st.position.z(),
                   st.yaw);
    }
  }
  for (std::FILE* f : {tum_vehicle_, tum_sensor_, frames_, actors_}) {
    if (f && std::ferror(f)) return Status::Internal("writing truth files in " + dir_ + ": " + std::strerror(errno));
  }
  return Status::Ok();
}

Status TruthWriter::Finish(const SimSummary& summary, const std::string& log_path, OutputFiles* files) {
  for (std::FILE** f : {&tum_vehicle_, &tum_sensor_, &frames_, &actors_}) {
    if (*f == nullptr) continue;
    const bool bad = std::ferror(*f) != 0;
    const int rc = std::fclose(*f);
    *f = nullptr;
    if (bad || rc != 0) return Status::Internal("writing truth files in " + dir_ + ": " + std::strerror(errno));
  }
  const SimConfig& c = sim_.config();
  const fs::path dir(dir_);
  auto tmp = [&](const std::string& name) {
    temp_names_.push_back(name);
    return (dir / (name + ".tmp")).string();
  };

  // world.json: frames, origin, seeds, parameters, counts, summary.
  json objects = json::object();
  for (const auto& o : sim_.world().objects())
    objects[std::string(ObjectKindName(o.kind))] = objects.value(std::string(ObjectKindName(o.kind)), 0) + 1;
  json actors = json::object();
  for (const auto& a : sim_.actors().actors())
    actors[std::string(ObjectKindName(a.kind))] = actors.value(std::string(ObjectKindName(a.kind)), 0) + 1;
  const LidarConfig& l = c.lidar;
  const LidarGeometry& g = sim_.lidar();
  core::Pose T_vg = core::Pose::Identity();
  T_vg.translation() = Vec3(c.gnss.antenna_x, c.gnss.antenna_y, c.gnss.antenna_z);
  json world = {
      {"format", "hdmap-sim-world"},
      {"format_version", 1},
      {"generator", std::string("hdmap-sim ") + hdmap::kVersion},
      {"frame",
       {{"name", "sim_world"},
        {"type", "LocalCartesian ENU (GeographicLib), x east, y north, z up, metres"},
        {"origin",
         {{"latitude_deg", c.origin.latitude_deg},
          {"longitude_deg", c.origin.longitude_deg},
          {"height_m", c.origin.height_m},
          {"vertical_datum", "WGS84 ellipsoid"}}}}},
      {"scenario", ScenarioName(c.scenario)},
      {"seed", c.seed},
      {"drive_seed", sim_.drive_seed()},
      {"start_time_ns", c.start_time_ns},
      {"log", fs::path(log_path).filename().string()},
      {"route",
       {{"length_m", c.route.length_m},
        {"margin_m", c.route.margin_m},
        {"curviness", c.route.curviness},
        {"mean_heading_rad", sim_.route().mean_heading()},
        {"lane_offset_m", c.drive.lane_offset_m},
        {"speed_mps", c.drive.speed_mps},
        {"speed_variation_mps", c.drive.speed_variation_mps},
        {"speed_period_s", c.drive.speed_period_s},
        {"duration_s", sim_.trajectory().Duration()}}},
      {"lidar",
       {{"sensor_id", l.sensor_id},
        {"beams", l.beams},
        {"rate_hz", l.rate_hz},
        {"vfov_deg", {g.vfov_min * 180 / M_PI, g.vfov_max * 180 / M_PI}},
        {"columns", g.columns},
        {"azimuth_resolution_deg", l.azimuth_resolution_deg},
        {"range_noise_sigma_m", l.range_noise_sigma_m},
        {"foliage_extra_sigma_m", l.foliage_extra_sigma_m},
        {"dropout_probability", l.dropout_probability},
        {"min_range_m", l.min_range_m},
        {"max_range_m", l.max_range_m},
        {"min_return_power", l.min_return_power},
        {"T_vehicle_sensor", Matrix(g.T_vehicle_sensor)}}},
      {"gnss",
       {{"horizontal_sigma_m", c.gnss.horizontal_sigma_m},
        {"vertical_sigma_m", c.gnss.vertical_sigma_m},
        {"bias_horizontal_sigma_m", c.gnss.bias_horizontal_sigma_m},
        {"bias_vertical_sigma_m", c.gnss.bias_vertical_sigma_m},
        {"bias_time_constant_s", c.gnss.bias_time_constant_s},
        {"fix_type", c.gnss.fix_type},
        {"T_vehicle_gnss", Matrix(T_vg)}}},
      {"attitude",
       {{"roll_sigma_deg", c.attitude.roll_sigma_deg},
        {"pitch_sigma_deg", c.attitude.pitch_sigma_deg},
        {"yaw_sigma_deg", c.attitude.yaw_sigma_deg},
        {"bias_sigma_deg", c.attitude.bias_sigma_deg},
        {"bias_time_constant_s", c.attitude.bias_time_constant_s}}},
      {"evidence_resolution_m", c.evidence_resolution_m},
      {"objects", objects},
      {"primitives", sim_.world().primitive_count()},
      {"actors", actors},
      {"summary",
       {{"frames", summary.frames},
        {"rays", summary.rays},
        {"points", summary.points},
        {"dynamic_points", summary.dynamic_points},
        {"changes", sim_.changes().size()},
        {"seconds", summary.seconds}}},
  };
  // The wall time differs between runs: keep it out of the bytes that must be reproducible.
  world["summary"].erase("seconds");
  HDMAP_RETURN_IF_ERROR(WriteText(tmp("world.json"), world.dump(2) + "\n"));

  char yaml[512];
  std::snprintf(yaml, sizeof(yaml),
                "# The simulator's world frame (sim_world): a local ENU frame at this WGS84 origin.\n"
                "projector_type: LocalCartesian\nvertical_datum: WGS84\nmap_origin:\n"
                "  latitude: %.9f\n  longitude: %.9f\n  altitude: %.4f\n",
                c.origin.latitude_deg, c.origin.longitude_deg, c.origin.height_m);
  HDMAP_RETURN_IF_ERROR(WriteText(tmp("map_projector_info.yaml"), yaml));

  if (c.scenario.changed) {
    const ChangeMask& mask = summary.mask;
    json list = json::array();
    for (const auto& ch : sim_.changes()) {
      json j = {{"id", ch.id},
                {"type", std::string(ChangeTypeName(ch.type))},
                {"kind", std::string(ObjectKindName(ch.kind))},
                {"base_object_id", ch.base_object_id == kNoObject ? json(nullptr) : json(ch.base_object_id)},
                {"changed_object_id", ch.changed_object_id == kNoObject ? json(nullptr) : json(ch.changed_object_id)},
                {"before", ch.has_before ? Box(ch.before) : json(nullptr)},
                {"after", ch.has_after ? Box(ch.after) : json(nullptr)},
                {"volume_m3", ch.volume_m3},
                {"route_s_m", ch.s},
                {"route_d_m", ch.d}};
      const Vec3 centroid = ch.has_after ? ch.after.center : ch.before.center;
      double lat, lon, h;
      sim_.ToGeodetic(centroid, &lat, &lon, &h);
      j["centroid"] = Vec(centroid);
      j["centroid_geodetic"] = {{"latitude_deg", lat}, {"longitude_deg", lon}, {"height_m", h}};
      if (ch.id < mask.regions.size()) {
        const MaskRegion& r = mask.regions[ch.id];
        const double vv = std::pow(mask.resolution_m, 3);
        json boxes = json::array();
        for (const auto& b : r.boxes) boxes.push_back(Bounds(b));
        j["mask"] = {{"regions", boxes},
                     {"added_voxels", r.added_voxels},
                     {"removed_voxels", r.removed_voxels},
                     {"observed_added_voxels", r.observed_added},
                     {"observed_removed_voxels", r.observed_removed},
                     {"added_volume_m3", r.added_voxels * vv},
                     {"removed_volume_m3", r.removed_voxels * vv},
                     {"added_bounds", Bounds(r.added_bounds)},
                     {"removed_bounds", Bounds(r.removed_bounds)}};
      }
      list.push_back(j);
    }
    json doc = {{"format", "hdmap-sim-changes"},
                {"format_version", 1},
                {"frame", "sim_world"},
                {"seed", c.seed},
                {"drive_seed", sim_.drive_seed()},
                {"mask",
                 {{"file", "change_mask.csv"},
                  {"resolution_m", mask.resolution_m},
                  {"index", "ix = floor(x / resolution_m), likewise y, z (sim_world)"},
                  {"voxels", mask.voxels.size()}}},
                {"changes", list}};
    HDMAP_RETURN_IF_ERROR(WriteText(tmp("changes.json"), doc.dump(2) + "\n"));
    const std::string mpath = tmp("change_mask.csv");
    std::FILE* f = std::fopen(mpath.c_str(), "wb");
    if (!f) return Status::Internal("cannot create " + mpath + ": " + std::strerror(errno));
    std::fprintf(f, "ix,iy,iz,change,change_id,observations\n");
    for (const auto& v : mask.voxels) {
      std::fprintf(f, "%d,%d,%d,%s,%u,%u\n", v.ix, v.iy, v.iz, v.change == VoxelChange::kAdded ? "added" : "removed",
                   v.change_id, v.observations);
    }
    const bool bad = std::ferror(f) != 0;
    if (std::fclose(f) != 0 || bad) return Status::Internal("writing " + mpath + ": " + std::strerror(errno));
  }

  // Rename everything into place.
  for (const auto& name : temp_names_) {
    std::error_code ec;
    fs::rename(dir / (name + ".tmp"), dir / name, ec);
    if (ec) return Status::Internal("cannot rename " + (dir / name).string() + ": " + ec.message());
  }
  if (files) {
    auto path = [&](const char* name) {
      for (const auto& n : temp_names_) {
        if (n == name) return (dir / name).string();
      }
      return std::string();
    };
    files->log = log_path;
    files->trajectory_vehicle = path("trajectory_vehicle.tum");
    files->trajectory_sensor = path("trajectory_sensor.tum");
    files->frames_csv = path("frames.csv");
    files->actors_csv = path("actors.csv");
    files->world_json = path("world.json");
    files->projector_yaml = path("map_projector_info.yaml");
    files->changes_json = path("changes.json");
    files->change_mask_csv = path("change_mask.csv");
  }
  temp_names_.clear();
  return Status::Ok();
}

Result<SimSummary> RunToDirectory(const Simulator& sim, const std::string& dir, const OutputOptions& options,
                                  OutputFiles* files) {
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) {
    return Status::InvalidArgument("output path exists and is not a directory: " + dir);
  }
  fs::create_directories(dir, ec);
  if (ec) return Status::Internal("cannot create directory " + dir + ": " + ec.message());
  const std::string log_path = (fs::path(dir) / "log.hdlog").string();
  if (!options.overwrite && fs::exists(log_path, ec)) {
    return Status::AlreadyExists(log_path + " exists (use overwrite)");
  }
  storage::LogWriterConfig wc;
  wc.overwrite = options.overwrite;
  wc.sync = options.sync;
  HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<storage::LogWriter> writer, storage::LogWriter::Open(log_path, wc));
  HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<TruthWriter> truth, TruthWriter::Open(sim, dir));
  auto summary = sim.Run([&](const hdmap::v1::DriveLogHeader& h) { return writer->WriteHeader(h); },
                         [&](const hdmap::v1::DriveLogFrame& f, const FrameTruth& t) {
                           HDMAP_RETURN_IF_ERROR(writer->WriteFrame(f));
                           return truth->AddFrame(t);
                         });
  if (!summary.ok()) {
    writer->Abandon();
    return summary.status();
  }
  HDMAP_RETURN_IF_ERROR(writer->Close());
  HDMAP_RETURN_IF_ERROR(truth->Finish(*summary, log_path, files));
  return summary;
}

Result<SimSummary> SimulateToLog(const SimConfig& config, const std::string& path, const FrameSink& on_frame,
                                 std::vector<ChangeRecord>* changes) {
  HDMAP_ASSIGN_OR_RETURN(auto sim, Simulator::Create(config));
  HDMAP_ASSIGN_OR_RETURN(auto writer, storage::LogWriter::Open(path));
  HDMAP_ASSIGN_OR_RETURN(SimSummary summary,
                         sim->Run([&](const hdmap::v1::DriveLogHeader& h) { return writer->WriteHeader(h); },
                                  [&](const hdmap::v1::DriveLogFrame& f, const FrameTruth& t) {
                                    if (on_frame) HDMAP_RETURN_IF_ERROR(on_frame(f, t));
                                    return writer->WriteFrame(f);
                                  }));
  HDMAP_RETURN_IF_ERROR(writer->Close());
  if (changes) *changes = sim->changes();
  return summary;
}

}  // namespace hdmap::tools::sim
