// Stage 2: the accepted frames ray cast through the dynamic filter's surfaces, then classified.
#include "log_frames.hpp"

namespace hdmap::workers::stages {

Result<core::DynamicMap> ClassifyDynamic(const JobContext& ctx, RegisteredLog& log, double* ms) {
  const auto t0 = std::chrono::steady_clock::now();
  if (!log.surfaces) return Status::Internal("dynamic stage: the registration stage's surfaces are missing");
  struct RayFrame {
    core::Points map_pts;
    core::Vec3 origin;
  };
  auto prepare = [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const AcceptedFrame* af,
                     const core::VehicleMotion& motion) -> Result<RayFrame> {
    HDMAP_ASSIGN_OR_RETURN(core::Points pts, WorkPoints(ctx.cfg, f, rig, motion));
    return RayFrame{core::Transformed(af->pose, pts), SensorOrigin(f, rig, af->pose)};
  };
  auto consume = [&](const hdmap::v1::DriveLogFrame&, const storage::SensorRig&, const AcceptedFrame* af,
                     RayFrame&& r) -> Status {
    return log.surfaces->AddRayScan(r.map_pts, r.origin, af->stamp_ns).status();
  };
  HDMAP_RETURN_IF_ERROR(StreamFrames<RayFrame>(ctx, "dynamic", &log, log.frames.size(), prepare, consume).status());
  core::DynamicMap dynamic = log.surfaces->Classify();
  log.surfaces.reset();
  *ms = MsSince(t0);
  return dynamic;
}

}  // namespace hdmap::workers::stages
