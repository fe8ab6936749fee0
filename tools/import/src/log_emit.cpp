#include "log_emit.hpp"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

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

Status ReadBinScan(const std::string& path, BinFields fields, std::vector<float>* values, size_t* stride,
                   bool* ambiguous) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return Status::NotFound("no such scan file: " + path);
  const uint64_t size = std::filesystem::file_size(path, ec);
  if (ec) return Status::Unavailable("cannot stat " + path + ": " + ec.message());
  const bool fits16 = size % 16 == 0, fits12 = size % 12 == 0;
  *ambiguous = false;
  size_t bytes_per = 16;
  if (fields == BinFields::kXyz) {
    bytes_per = 12;
  } else if (fields == BinFields::kAuto) {
    bytes_per = fits16 || !fits12 ? 16 : 12;
    *ambiguous = fits16 && fits12;
  }
  if (size % bytes_per != 0) {
    return Status::InvalidArgument(path + ": size " + std::to_string(size) + " is not a multiple of the " +
                                   std::to_string(bytes_per) + "-byte record");
  }
  if (size > (1ull << 31)) return Status::InvalidArgument(path + ": larger than 2 GiB");
  *stride = bytes_per / 4;
  values->resize(size / 4);
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::Unavailable("cannot open " + path);
  in.read(reinterpret_cast<char*>(values->data()), static_cast<std::streamsize>(size));
  if (static_cast<uint64_t>(in.gcount()) != size) return Status::Unavailable("short read from " + path);
  return Status::Ok();
}

}  // namespace hdmap::tools::internal
