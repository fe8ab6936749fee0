// Stage 1: every frame registered against the map around its predicted pose
// (core::FrameRegistrar); accepted frames feed the dynamic filter's surfaces.
#include <map>
#include <sstream>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "log_frames.hpp"

namespace hdmap::workers::stages {
namespace {

// The NDT target around a predicted pose: the map's tiles within map_radius_m, rebuilt only when
// that set of tiles changes.
class TargetCache {
 public:
  TargetCache(const JobContext& ctx, MapSnapshot& cache) : ctx_(ctx), cache_(cache) {}

  Result<const core::NdtPyramid*> Around(const core::Pose& predicted) {
    const core::Vec3 c = predicted.translation();
    const double r = ctx_.cfg.registration.map_radius_m;
    std::vector<core::TileKey> keys;
    for (const auto& k : ctx_.grid.KeysInBox(c.x() - r, c.y() - r, c.x() + r, c.y() + r)) {
      if (cache_.Exists(k)) keys.push_back(k);
    }
    if (keys == keys_) return pyramid_ ? &*pyramid_ : nullptr;
    keys_ = keys;
    pyramid_.reset();
    if (keys.empty()) return static_cast<const core::NdtPyramid*>(nullptr);
    std::vector<std::shared_ptr<const core::Tile>> held;
    std::vector<const core::Tile*> tiles;
    const auto& res = ctx_.in.map.tile_config.ndt_resolutions;
    size_t finest = 0;
    for (size_t l = 1; l < res.size(); ++l) {
      if (res[l] < res[finest]) finest = l;
    }
    size_t fine_cells = 0;
    for (const auto& k : keys) {
      HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> t, cache_.Get(k));
      if (!t) continue;
      fine_cells += t->NumCells(finest);
      tiles.push_back(t.get());
      held.push_back(std::move(t));
    }
    if (fine_cells < ctx_.cfg.registration.min_map_cells) return static_cast<const core::NdtPyramid*>(nullptr);
    auto pyramid = core::NdtPyramidFromTiles(tiles);
    if (pyramid.ok()) pyramid_ = std::move(*pyramid);
    return pyramid_ ? &*pyramid_ : nullptr;
  }

 private:
  const JobContext& ctx_;
  MapSnapshot& cache_;
  std::vector<core::TileKey> keys_;
  std::optional<core::NdtPyramid> pyramid_;
};

// "only 3 of 40 frames registered against the map (needs 50%); rejected: low_nvtl 2, no_map 35"
Status TooFewRegistered(const RegisteredLog& log, double min_ratio) {
  std::map<std::string, int> reasons;
  for (const auto& q : log.frames) {
    if (!q.accepted) ++reasons[q.reject_reason.substr(0, q.reject_reason.find(':'))];
  }
  std::string why;
  for (const auto& [r, c] : reasons) why += (why.empty() ? "" : ", ") + r + " " + std::to_string(c);
  return Status::FailedPrecondition("only " + std::to_string(log.accepted.size()) + " of " +
                                    std::to_string(log.frames.size()) + " frames registered against the map (needs " +
                                    std::to_string(static_cast<int>(min_ratio * 100)) + "%); rejected: " + why);
}

// A log none of whose frames could be placed on the map (no GNSS fix, no anchor for its own
// poses) fails with the frames named, rather than as "too few registered".
Status CheckPlaced(const RegisteredLog& log) {
  if (!log.accepted.empty()) return Status::Ok();
  std::ostringstream msg;
  msg << "the log cannot be placed on the map: frames ";
  size_t count = 0;
  for (size_t i = 0; i < log.frames.size(); ++i) {
    if (log.frames[i].reject_reason != "no_gnss") return Status::Ok();
    if (i > 0 && log.frames[i].index == log.frames[i - 1].index + 1) continue;
    // The start of a run of consecutive indices, and its end.
    size_t j = i;
    while (j + 1 < log.frames.size() && log.frames[j + 1].index == log.frames[j].index + 1) ++j;
    msg << (count++ ? ", " : "") << log.frames[i].index;
    if (j > i) msg << "-" << log.frames[j].index;
  }
  msg << " have no GNSS fix and the log gives no anchor for its own poses (DriveLogHeader.T_map_local)";
  return Status::FailedPrecondition(msg.str());
}

}  // namespace

Result<RegisteredLog> Register(const JobContext& ctx, MapSnapshot& cache) {
  const auto t0 = std::chrono::steady_clock::now();
  const RegistrationConfig& rc = ctx.cfg.registration;
  RegisteredLog log;
  HDMAP_ASSIGN_OR_RETURN(core::FrameRegistrar registrar, core::FrameRegistrar::Create(rc, ctx.cfg.num_threads));
  core::DynamicConfig dc = ctx.cfg.dynamic;
  dc.num_threads = ctx.cfg.num_threads;
  HDMAP_ASSIGN_OR_RETURN(core::DynamicAccumulator surfaces, core::DynamicAccumulator::Create(dc));
  log.surfaces.emplace(std::move(surfaces));
  TargetCache targets(ctx, cache);
  const core::TargetFn target = [&](const core::Pose& predicted) { return targets.Around(predicted); };
  // Prepared ahead, in parallel: the GNSS/INS prior, the work points and the alignment source.
  struct RegFrame {
    std::optional<core::Pose> prior, local_pose;
    core::Points pts, source;
  };
  auto prepare = [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const AcceptedFrame*,
                     const core::VehicleMotion& motion) -> Result<RegFrame> {
    RegFrame r;
    if (storage::HasGnssFix(f)) {
      auto p = storage::GnssInsPose(f, ctx.in.projector, rig, motion);
      if (p.ok()) r.prior = *p;
    }
    if (f.has_t_local_vehicle()) {
      r.local_pose = storage::PoseFromTransform(f.t_local_vehicle());
      // No fix: the log's own pose, anchored in the map by its header.
      if (!r.prior && rig.has_T_map_local) r.prior = rig.T_map_local * *r.local_pose;
    }
    HDMAP_ASSIGN_OR_RETURN(r.pts, WorkPoints(ctx.cfg, f, rig, motion));
    r.source = core::VoxelDownsample(r.pts, rc.source_voxel_m);
    return r;
  };
  // In log order: registration, then the accepted frame's surfaces.
  auto consume = [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const AcceptedFrame*,
                     RegFrame&& r) -> Status {
    core::FrameToRegister in;
    in.stamp_ns = f.timestamp_ns();
    in.prior = r.prior;
    in.local_pose = r.local_pose;
    if (f.has_odometry()) in.odometry = core::WheelOdometry{f.odometry().speed_mps(), f.odometry().yaw_rate_rps()};
    in.source = &r.source;
    HDMAP_ASSIGN_OR_RETURN(core::FrameRegistration reg, registrar.Register(in, target));
    if (reg.predicted) log.points_read += r.pts.size();
    log.bootstrap_frames += reg.bootstrap_search;
    FrameOutcome& q = log.frames.emplace_back();
    q.index = f.index();
    q.timestamp_ns = f.timestamp_ns();
    q.accepted = reg.accepted;
    q.reject_reason = std::move(reg.reject_reason);
    q.alignment = std::move(reg.alignment);
    if (!q.accepted) return Status::Ok();
    const core::Alignment& a = *q.alignment;
    AcceptedFrame af;
    af.index = f.index();
    af.stamp_ns = f.timestamp_ns();
    af.pose = a.transform;
    af.quality = core::FrameQualityFromAlignment(a);
    log.accepted_by_index[af.index] = log.accepted.size();
    log.accepted.push_back(af);
    return log.surfaces->AddSurfaceScan(core::Transformed(a.transform, r.pts), SensorOrigin(f, rig, a.transform));
  };
  HDMAP_ASSIGN_OR_RETURN(const uint64_t n, StreamFrames<RegFrame>(ctx, "register", nullptr, 0, prepare, consume));
  log.ms = MsSince(t0);
  if (n == 0) return Status::FailedPrecondition("the log has no frames");
  HDMAP_RETURN_IF_ERROR(CheckPlaced(log));
  const double ratio = static_cast<double>(log.accepted.size()) / static_cast<double>(n);
  if (ratio < rc.min_accepted_ratio) return TooFewRegistered(log, rc.min_accepted_ratio);
  return log;
}

}  // namespace hdmap::workers::stages
