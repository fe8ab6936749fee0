/// @file frame_registrar.hpp
/// @brief Scan-to-map registration of a drive log's frames, in log order: a motion prediction
/// from the last registered poses, multi-resolution NDT against the map around it, the
/// acceptance gates, and a bootstrap search when the motion chain holds no trusted pose.
///
/// Per frame (FrameRegistrar::Register):
///  1. *prediction*: the previous registered pose moved by the motion since it: from the frames'
///     own poses in the log's local frame when both carry one (odometry, an INS solution), else
///     the frame's wheel odometry over the interval, else constant velocity from the two poses
///     before; replaced by the prior when it lies farther than max_gnss_deviation_m from it. With no previous pose (the
///     first frame, or after reset_after_rejections rejections in a row) the prediction is the
///     prior: a *bootstrap* frame.
///  2. *alignment* from the prediction; a bootstrap frame is also aligned from a grid of starts
///     around it (±k·bootstrap_step_m along and across the heading, k ≤ bootstrap_steps) and
///     keeps the converged result with the highest NVTL.
///  3. *gates*: converged; correction |registered − predicted| ≤ max_correction_m (bootstrap:
///     max_bootstrap_correction_m) and ≤ max_correction_deg; NVTL ≥ min_nvtl.
/// Reject reasons (stable strings, reported per frame): `no_gnss`, `too_few_points`, `no_map`,
/// `alignment_error: <message>`, `not_converged: <stop reason>`, `correction_too_large`,
/// `low_nvtl`.
///
/// Thread-safety: one FrameRegistrar serves one log, called from one thread at a time with the
/// frames in log order; the NDT inside uses `num_threads`. Deterministic for a given sequence of
/// frames and targets. Units: m, degrees where named `_deg`, ns for stamps.
#pragma once

#include <functional>
#include <optional>
#include <string>

#include "hdmap/core/geometry/motion.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::core {

struct RegistrationConfig {
  NdtConfig ndt;                      ///< the engine's defaults (DIRECT7), multi-resolution over the tile layers
  double source_voxel_m = 0.5;        ///< scan downsampling for the alignment
  double min_range_m = 2.0;           ///< points closer to the sensor are dropped (the ego vehicle)
  double max_range_m = 80.0;          ///< and farther ones
  double map_radius_m = 60.0;         ///< tiles within this x/y distance of the prediction form the target
  size_t min_map_cells = 50;          ///< fewer finest-layer cells there: the frame is rejected ("no_map")
  double max_correction_m = 3.0;      ///< |registered − predicted| gate (GNSS noise 1–2 m plus bias)
  double max_correction_deg = 5.0;    ///< rotation gate
  double max_gnss_deviation_m = 8.0;  ///< a prediction farther than this from the GNSS prior is replaced by it
  double min_nvtl = 0.5;              ///< accepted frames need at least this NVTL
  /// Bootstrap grid: a GNSS prior's error can exceed the NDT basin, and a wrong minimum found
  /// from it would seed every later prediction (docs/workers.md). 0 steps: the prior only.
  double bootstrap_step_m = 2.0;  ///< in (0, ∞)
  int bootstrap_steps = 2;        ///< in [0, 5]: a (2·steps + 1)² grid
  double max_bootstrap_correction_m = 6.0;
  /// This many rejected frames in a row end the motion chain: the next frame bootstraps (a chain
  /// anchored wrong predicts wrong, and the correction gate then rejects the right pose).
  int reset_after_rejections = 2;   ///< ≥ 1
  double min_accepted_ratio = 0.5;  ///< in [0, 1]: a log with fewer accepted frames fails
  Status Validate() const;
};

/// Wheel odometry of a frame (vehicle frame, planar).
struct WheelOdometry {
  double speed_mps = 0.0;
  double yaw_rate_rps = 0.0;
};

/// One frame to register.
struct FrameToRegister {
  int64_t stamp_ns = 0;
  std::optional<Pose> prior;              ///< T_map_vehicle from GNSS/INS, or from an anchored local pose
  std::optional<Pose> local_pose;         ///< T_local_vehicle, when the frame carries one
  std::optional<WheelOdometry> odometry;  ///< when the frame carries it
  const Points* source = nullptr;         ///< vehicle frame, downsampled to source_voxel_m
};

/// The NDT target around a predicted pose; nullptr where the map is too thin (fewer than
/// min_map_cells finest-layer cells). Called at most once per frame.
using TargetFn = std::function<Result<const NdtPyramid*>(const Pose& predicted)>;

/// What Register decided for one frame.
struct FrameRegistration {
  bool accepted = false;
  std::string reject_reason;           ///< empty when accepted
  std::optional<Pose> predicted;       ///< none: no prior and no motion chain (`no_gnss`)
  bool bootstrap_search = false;       ///< the bootstrap grid was searched
  std::optional<Alignment> alignment;  ///< the alignment kept, once NDT ran without error
};

class FrameRegistrar {
 public:
  /// Errors: INVALID_ARGUMENT for a config that fails Validate.
  static Result<FrameRegistrar> Create(const RegistrationConfig& config, int num_threads);
  /// Registers the next frame of the log. Errors: only `target`'s (a frame that cannot be
  /// registered is a rejection, not an error).
  Result<FrameRegistration> Register(const FrameToRegister& frame, const TargetFn& target);

 private:
  explicit FrameRegistrar(const RegistrationConfig& config) : cfg_(config) {}
  std::optional<Pose> Predict(const FrameToRegister& frame, bool* bootstrap);
  RegistrationConfig cfg_;
  // The motion chain: the last two accepted poses (has_*: whether they are set).
  Pose last_pose_ = Pose::Identity(), before_last_pose_ = Pose::Identity();
  Pose last_local_ = Pose::Identity();  // the last accepted frame's local pose ...
  bool has_last_local_ = false;         // ... when it had one
  bool has_last_ = false, has_before_last_ = false;
  int64_t last_t_ = 0, before_last_t_ = 0;
  int rejected_in_row_ = 0;
};

}  // namespace hdmap::core
