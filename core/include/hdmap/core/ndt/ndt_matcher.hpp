/// @file ndt_matcher.hpp
/// @brief NDT scan registration: point-to-distribution (P2D, Magnusson 2009) and
/// distribution-to-distribution (D2D, Stoyanov et al. 2012), single or multi-resolution.
///
/// `Align(map, scan, T_map_scan_init, config)` finds T_map_scan maximizing Magnusson's score
///   s(T) = Σ_points Σ_neighbour cells  -d1 · exp(-d2/2 · qᵀ Σ⁻¹ q),   q = T·p - μ,
/// (Gaussian + uniform outlier mixture; d1, d2 from the resolution and the outlier ratio,
/// Magnusson 2009 eq. 6.8-6.9) with Newton steps on SE(3): analytic gradient and Hessian
/// (eq. 6.12-6.13, re-derived for a left-applied rotation vector), a backtracking line search
/// on the score, and convergence on step size.
///
/// Parametrization: ξ = (tx ty tz rx ry rz); an increment is applied on the left in the target
/// (map) frame, rotating about the pivot c = T·p̄ (p̄: the centroid of the scan's finite points,
/// in the scan frame; for D2D the centroid of the source cell means), i.e.
///   x ↦ exp([ω]×)(x − c) + c + v.
/// Linearizing about the scan instead of either frame's origin makes accuracy and basin
/// independent of where the frames sit (UTM-scale coordinates included). The reported 6×6
/// covariance uses the same parameters (m², rad²): rotation about the scan centroid, translation
/// of that centroid, both in target-frame axes.
///
/// Determinism: points are processed in fixed-size chunks, each chunk summed on its own and the
/// chunk sums reduced in index order, so results are bit-identical for any thread count.
/// Thread safety: Align is a free function over immutable inputs; call it from any thread.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/ndt/ndt_map.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::core {

/// Which map cells score a transformed point.
enum class NeighborMode {
  kDirect1 = 1,    ///< the voxel containing the point
  kDirect7 = 7,    ///< plus its 6 face neighbours
  kDirect27 = 27,  ///< plus all 26 neighbours
};

struct NdtConfig {
  NeighborMode neighbors = NeighborMode::kDirect7;
  double outlier_ratio = 0.55;        ///< uniform outlier share in the score mixture (PCL default)
  int max_iterations = 30;            ///< Newton iterations per resolution level
  double translation_epsilon = 1e-3;  ///< converged when the step moves < this (m) ...
  double rotation_epsilon = 1e-4;     ///< ... and rotates < this (rad)
  double max_step_translation = 1.0;  ///< Newton step capped to this translation (m) ...
  double max_step_rotation = 0.15;    ///< ... and this rotation (rad)
  int num_threads = 1;                ///< TBB threads for score evaluation (0 = all cores)
  /// Degeneracy: the result is flagged when, in the geometric (point-to-plane) information of the
  /// cells the points land in, the marginal translation or rotation block has λmin/λmax below
  /// this. A straight corridor or an open lot measures < 1e-3; the real outdoor pairs > 0.05.
  double degeneracy_ratio = 0.01;
  /// Multi-resolution only: at levels coarser than the finest, the scan is first voxel-
  /// downsampled at level_resolution × this factor (0 disables).
  double coarse_source_leaf_factor = 0.5;
};

enum class StopReason {
  kConverged,          ///< step below the epsilons
  kMaxIterations,      ///< iteration cap reached (converged = false)
  kNoImprovement,      ///< line search found no better score: at a (local) optimum
  kNoCorrespondences,  ///< no transformed point landed near a map cell
};
const char* StopReasonName(StopReason r);

struct Alignment {
  Pose transform = Pose::Identity();  ///< T_map_scan
  bool converged = false;
  StopReason reason = StopReason::kMaxIterations;
  int iterations = 0;                 ///< Newton iterations, summed over levels
  double score = 0.0;                 ///< s(T) at the result (finest level)
  double transform_probability = 0.0; ///< score / points used (Autoware)
  double nvtl = 0.0;                  ///< mean best single-cell score over points with a cell (Autoware)
  Mat6 covariance = Mat6::Zero();     ///< Laplace approximation (−H)⁻¹, order tx ty tz rx ry rz
  Mat6 hessian = Mat6::Zero();        ///< Hessian of the score at the result
  bool degenerate = false;
  /// Unit direction (tx ty tz rx ry rz) of the weakest constrained block: translation part or
  /// rotation part set, the other zero.
  Vec6 weakest_direction = Vec6::Zero();
  double translation_condition = 0.0;  ///< λmin/λmax of the marginal translation information
  double rotation_condition = 0.0;     ///< λmin/λmax of the marginal rotation information
  size_t points_used = 0;             ///< finite input points
  size_t points_dropped = 0;          ///< NaN/Inf points dropped
  size_t points_with_cells = 0;       ///< used points that found at least one cell at the result
  std::vector<double> iteration_scores;  ///< score after each accepted step (all levels)
  Vec3 pivot = Vec3::Zero();          ///< p̄, the linearization pivot in the scan frame (see above)
};

/// Point-to-distribution NDT of `scan` (scan frame) against `map`, from T_map_scan_init.
/// Errors: INVALID_ARGUMENT for an empty scan (after dropping non-finite points), an empty map,
/// a non-finite initial pose or a bad config. No overlap gives converged = false, reason
/// kNoCorrespondences, never a silent identity.
Result<Alignment> Align(const NdtMap& map, const Points& scan, const Pose& T_map_scan_init,
                        const NdtConfig& config = {});
/// Multi-resolution P2D: aligns at each level coarse→fine, each starting from the previous result.
Result<Alignment> Align(const NdtPyramid& map, const Points& scan, const Pose& T_map_scan_init,
                        const NdtConfig& config = {});
/// D2D NDT of a source NDT model against `map` (both at comparable resolutions). Same result.
Result<Alignment> AlignD2D(const NdtMap& map, const NdtMap& source, const Pose& T_map_source_init,
                           const NdtConfig& config = {});

/// Magnusson's mixture constants for a resolution and outlier ratio (d1 < 0, d2 > 0).
struct ScoreConstants {
  double d1, d2;
};
ScoreConstants ComputeScoreConstants(double resolution, double outlier_ratio);

/// Score, gradient and Hessian at T (exposed for tests: finite-difference checks).
struct ScoreDerivatives {
  double score = 0.0;
  Vec6 gradient = Vec6::Zero();
  Mat6 hessian = Mat6::Zero();
  double nvtl_sum = 0.0;
  size_t points_with_cells = 0;
};
ScoreDerivatives EvaluateP2D(const NdtMap& map, const Points& scan, const Vec3& pivot, const Pose& T_map_scan,
                             const NdtConfig& config, bool with_hessian = true);
/// Applies a parameter increment ξ = (v, ω) to T about pivot p̄ (scan frame) as documented above.
Pose ApplyIncrement(const Pose& T, const Vec6& xi, const Vec3& pivot);
/// p̄ for a scan: the centroid of its points (accumulated relative to the first point).
Vec3 ScanCentroid(const Points& scan);

}  // namespace hdmap::core
