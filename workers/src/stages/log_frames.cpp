#include "log_frames.hpp"

namespace hdmap::workers::stages {

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

Status ProgressReporter::Report(const std::string& stage, uint64_t done, uint64_t total) const {
  if (!fn_) return Status::Ok();
  storage::JobProgress p;
  p.stage = stage;
  p.frames_done = done;
  p.frames_total = total;
  const double elapsed = MsSince(t_start_) / 1000.0;
  // Three passes over the log of comparable cost per frame (register, dynamic, change); the
  // publish stage reads no frames.
  const double stage_index = stage == "register" ? 0 : stage == "dynamic" ? 1 : stage == "change" ? 2 : 3;
  const double frac = total > 0 ? (stage_index + static_cast<double>(done) / static_cast<double>(total)) / 3.0 : 0.0;
  p.eta_s = frac > 0.01 ? std::max(0.0, elapsed / frac - elapsed) : 0.0;
  return fn_(p);
}

Result<FrameStream> FrameStream::Open(const std::string& path) {
  FrameStream s;
  HDMAP_ASSIGN_OR_RETURN(s.reader_, storage::LogReader::Open(path));
  HDMAP_ASSIGN_OR_RETURN(s.header_, s.reader_->ReadHeader());
  HDMAP_RETURN_IF_ERROR(s.validator_.CheckHeader(s.header_).WithContext(path));
  s.rig_ = storage::SensorRig::FromHeader(s.header_);
  s.path_ = path;
  HDMAP_ASSIGN_OR_RETURN(s.have_ahead_, s.ReadValidated(&s.ahead_));
  return s;
}

Result<bool> FrameStream::ReadValidated(hdmap::v1::DriveLogFrame* f) {
  HDMAP_ASSIGN_OR_RETURN(bool have, reader_->Next(f));
  if (have) HDMAP_RETURN_IF_ERROR(validator_.CheckFrame(*f).WithContext(path_));
  return have;
}

Result<bool> FrameStream::Next(hdmap::v1::DriveLogFrame* f, core::VehicleMotion* motion) {
  if (!have_ahead_) return false;
  f->Swap(&ahead_);
  HDMAP_ASSIGN_OR_RETURN(have_ahead_, ReadValidated(&ahead_));
  last_motion_ = storage::FrameMotion(*f, have_ahead_ ? &ahead_ : nullptr, last_motion_);
  if (motion) *motion = last_motion_;
  return true;
}

size_t FramesInFlight(int num_threads) {
  const int t = num_threads > 0 ? num_threads : static_cast<int>(std::thread::hardware_concurrency());
  return t <= 1 ? 1 : static_cast<size_t>(2 * t);
}

Result<core::Points> WorkPoints(const PipelineConfig& cfg, const hdmap::v1::DriveLogFrame& f,
                                const storage::SensorRig& rig, const core::VehicleMotion& motion,
                                std::vector<uint8_t>* labels, core::Points* full) {
  storage::FramePointOptions po;
  po.min_range_m = cfg.registration.min_range_m;
  po.max_range_m = cfg.registration.max_range_m;
  // Per-thread scratch: the full-resolution points (a few MB) are only an intermediate here, and a
  // fresh buffer per frame is page-faulted in every time.
  thread_local core::Points pts;
  thread_local storage::LidarScan scratch;
  HDMAP_RETURN_IF_ERROR(storage::FramePoints(f, rig, po, motion, &pts, &scratch, labels).status());
  if (labels && full && std::any_of(labels->begin(), labels->end(), [](uint8_t l) { return l != 0; })) {
    *full = pts;
  } else if (labels) {
    labels->clear();
  }
  if (cfg.work_voxel_m > 0) return core::VoxelDownsample(pts, cfg.work_voxel_m);
  return pts;
}

core::Vec3 SensorOrigin(const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const core::Pose& pose) {
  auto it = rig.T_vehicle_sensor.find(f.sensor_id());
  return pose *
         (it == rig.T_vehicle_sensor.end() ? core::Vec3(core::Vec3::Zero()) : core::Vec3(it->second.translation()));
}

}  // namespace hdmap::workers::stages
