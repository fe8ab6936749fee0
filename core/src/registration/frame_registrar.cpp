#include "hdmap/core/registration/frame_registrar.hpp"

#include <cmath>

namespace hdmap::core {
namespace {
constexpr double kDeg = M_PI / 180.0;
}  // namespace

Status RegistrationConfig::Validate() const {
  auto pos = [](double v) { return std::isfinite(v) && v > 0; };
  if (!pos(source_voxel_m) || !pos(map_radius_m) || !pos(max_correction_m) || !pos(max_correction_deg) ||
      !pos(max_gnss_deviation_m) || !(min_range_m >= 0) || !(max_range_m > min_range_m)) {
    return Status::InvalidArgument("registration config: sizes, ranges and gates must be positive and finite");
  }
  if (!(min_accepted_ratio >= 0 && min_accepted_ratio <= 1) || !std::isfinite(min_nvtl)) {
    return Status::InvalidArgument("registration config: min_accepted_ratio in [0, 1], finite min_nvtl");
  }
  if (!pos(bootstrap_step_m) || bootstrap_steps < 0 || bootstrap_steps > 5 || !pos(max_bootstrap_correction_m) ||
      reset_after_rejections < 1) {
    return Status::InvalidArgument(
        "registration config: bootstrap_step_m and max_bootstrap_correction_m > 0, bootstrap_steps in [0, 5], "
        "reset_after_rejections >= 1");
  }
  return Status::Ok();
}

Result<FrameRegistrar> FrameRegistrar::Create(const RegistrationConfig& config, int num_threads) {
  HDMAP_RETURN_IF_ERROR(config.Validate());
  FrameRegistrar r(config);
  r.cfg_.ndt.num_threads = num_threads;
  return r;
}

std::optional<Pose> FrameRegistrar::Predict(const FrameToRegister& f, bool* bootstrap) {
  if (rejected_in_row_ >= cfg_.reset_after_rejections) has_last_ = has_before_last_ = false;
  const double dt = has_last_ ? static_cast<double>(f.stamp_ns - last_t_) * 1e-9 : 0.0;
  *bootstrap = !(has_last_ && dt > 0);
  if (*bootstrap) return f.prior;
  VehicleMotion m;
  if (f.local_pose && has_last_local_) {
    m.delta = last_local_.inverse() * *f.local_pose;
    m.dt = dt;
    m.valid = true;
  } else if (f.odometry) {
    m = MotionFromWheelOdometry(f.odometry->speed_mps, f.odometry->yaw_rate_rps, dt);
  }
  if (!m.valid && has_before_last_ && last_t_ - before_last_t_ > 0) {
    const VehicleMotion cv =
        MotionBetween(before_last_pose_, last_pose_, static_cast<double>(last_t_ - before_last_t_) * 1e-9);
    m.delta = InterpolateMotion(cv, dt / cv.dt);
    m.valid = true;
  }
  Pose predicted = last_pose_ * (m.valid ? m.delta : Pose::Identity());
  if (f.prior && (predicted.translation() - f.prior->translation()).norm() > cfg_.max_gnss_deviation_m) {
    predicted = *f.prior;
  }
  return predicted;
}

Result<FrameRegistration> FrameRegistrar::Register(const FrameToRegister& f, const TargetFn& target_fn) {
  FrameRegistration out;
  auto reject = [&](std::string why) -> Result<FrameRegistration> {
    out.reject_reason = std::move(why);
    ++rejected_in_row_;
    return std::move(out);
  };
  bool bootstrap = false;
  out.predicted = Predict(f, &bootstrap);
  if (!out.predicted) return reject("no_gnss");
  const Pose& predicted = *out.predicted;
  if (!f.source || f.source->size() < 50) return reject("too_few_points");
  HDMAP_ASSIGN_OR_RETURN(const NdtPyramid* target, target_fn(predicted));
  if (!target) return reject("no_map");
  auto aligned = Align(*target, *f.source, predicted, cfg_.ndt);
  if (!aligned.ok()) return reject("alignment_error: " + aligned.status().message());
  if (bootstrap) {
    for (int ix = -cfg_.bootstrap_steps; ix <= cfg_.bootstrap_steps; ++ix) {
      for (int iy = -cfg_.bootstrap_steps; iy <= cfg_.bootstrap_steps; ++iy) {
        if (ix == 0 && iy == 0) continue;
        Pose start = predicted;
        start.translate(Vec3(ix * cfg_.bootstrap_step_m, iy * cfg_.bootstrap_step_m, 0.0));  // vehicle frame
        auto other = Align(*target, *f.source, start, cfg_.ndt);
        if (!other.ok() || !other->converged) continue;
        if (!aligned->converged || other->nvtl > aligned->nvtl) aligned = std::move(other);
      }
    }
    out.bootstrap_search = cfg_.bootstrap_steps > 0;
  }
  out.alignment = std::move(*aligned);
  const Alignment& a = *out.alignment;
  const Pose corr = a.transform * predicted.inverse();
  if (!a.converged) return reject(std::string("not_converged: ") + StopReasonName(a.reason));
  if (corr.translation().norm() > (bootstrap ? cfg_.max_bootstrap_correction_m : cfg_.max_correction_m) ||
      Eigen::AngleAxisd(corr.linear()).angle() > cfg_.max_correction_deg * kDeg) {
    return reject("correction_too_large");
  }
  if (a.nvtl < cfg_.min_nvtl) return reject("low_nvtl");
  out.accepted = true;
  rejected_in_row_ = 0;
  before_last_pose_ = last_pose_;
  has_before_last_ = has_last_;
  before_last_t_ = last_t_;
  last_pose_ = a.transform;
  has_last_local_ = f.local_pose.has_value();
  if (has_last_local_) last_local_ = *f.local_pose;
  has_last_ = true;
  last_t_ = f.stamp_ns;
  return out;
}

}  // namespace hdmap::core
