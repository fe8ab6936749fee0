#include "log_emit.hpp"

#include <cmath>
#include <cstring>
#include <filesystem>

#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/lidar_points.hpp"

namespace hdmap::tools::internal {

void SetTransform(const core::Pose& T, hdmap::v1::Transform* out) { *out = storage::TransformFromPose(T); }

hdmap::v1::DriveLogHeader MakeImportHeader(const ImportLogOptions& o, const std::string& out_log,
                                           const std::string& default_model, uint32_t default_beams,
                                           const core::Pose& T_vehicle_sensor) {
  hdmap::v1::DriveLogHeader h;
  h.set_format_version(1);
  std::string id = o.log_id;
  if (id.empty()) id = std::filesystem::path(out_log).stem().string();
  if (id.empty()) id = "import";
  h.set_log_id(id);
  h.set_vehicle_id(o.vehicle_id);
  h.set_map_id(o.map_id);
  auto* s = h.add_sensors();
  s->set_id(o.sensor_id);
  s->set_model(o.sensor_model.empty() ? default_model : o.sensor_model);
  SetTransform(T_vehicle_sensor, s->mutable_t_vehicle_sensor());
  s->set_beams(o.beams ? o.beams : default_beams);
  s->set_rate_hz(o.rate_hz);
  return h;
}

Result<size_t> PackScan(storage::LidarScan* scan, hdmap::v1::DriveLogFrame* frame, uint64_t* dropped) {
  const size_t n = scan->size();
  const bool has_i = !scan->intensity.empty(), has_t = !scan->time_offset.empty(), has_r = !scan->ring.empty();
  size_t kept = 0;
  for (size_t i = 0; i < n; ++i) {
    const bool finite = scan->xyz[i].allFinite() && (!has_i || std::isfinite(scan->intensity[i])) &&
                        (!has_t || std::isfinite(scan->time_offset[i]));
    if (!finite) {
      ++*dropped;
      continue;
    }
    scan->xyz[kept] = scan->xyz[i];
    if (has_i) scan->intensity[kept] = scan->intensity[i];
    if (has_t) scan->time_offset[kept] = scan->time_offset[i];
    if (has_r) scan->ring[kept] = scan->ring[i];
    ++kept;
  }
  scan->xyz.resize(kept);
  if (has_i) scan->intensity.resize(kept);
  if (has_t) scan->time_offset.resize(kept);
  if (has_r) scan->ring.resize(kept);
  HDMAP_RETURN_IF_ERROR(storage::PackLidarScan(*scan, frame->mutable_points()));
  return kept;
}

Result<std::unique_ptr<LogEmitter>> LogEmitter::Open(const std::string& out_log,
                                                     const hdmap::v1::DriveLogHeader& header,
                                                     const ImportLogOptions& o) {
  auto e = std::make_unique<LogEmitter>();
  HDMAP_RETURN_IF_ERROR(e->validator_.CheckHeader(header).WithContext("drive-log header"));
  storage::LogWriterConfig wc;
  wc.overwrite = o.overwrite;
  wc.sync = o.sync;
  HDMAP_ASSIGN_OR_RETURN(e->writer_, storage::LogWriter::Open(out_log, wc));
  HDMAP_RETURN_IF_ERROR(e->writer_->WriteHeader(header));
  return e;
}

Status LogEmitter::Emit(hdmap::v1::DriveLogFrame* frame, const std::string& what) {
  frame->set_index(frames_);
  HDMAP_RETURN_IF_ERROR(validator_.CheckFrame(*frame).WithContext(what));
  HDMAP_RETURN_IF_ERROR(writer_->WriteFrame(*frame).WithContext(what));
  ++frames_;
  return Status::Ok();
}

Status LogEmitter::Close() { return writer_->Close(); }

void ScanFromCloud(Cloud&& cloud, storage::LidarScan* scan) {
  scan->xyz.resize(cloud.points.size());
  for (size_t k = 0; k < cloud.points.size(); ++k) scan->xyz[k] = cloud.points[k].cast<float>();
  scan->intensity = std::move(cloud.intensity);
  scan->ring = std::move(cloud.ring);
  scan->time_offset.clear();
  scan->label.clear();
}

}  // namespace hdmap::tools::internal
