#include "hdmap/core/ndt/ndt_matcher.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <array>
#include <cstdio>
#include <cmath>
#include <functional>

#include <Eigen/Eigenvalues>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "ndt_map_impl.hpp"

namespace hdmap::core {
namespace {

// Points per chunk: each chunk is summed on its own, chunk sums are reduced in index order, so
// the result does not depend on how TBB schedules chunks (bit-identical across thread counts).
constexpr size_t kChunkSize = 256;
// exp(-kMaxExponent) is below 1e-13 of a cell's peak score: skipping such terms changes nothing
// measurable and saves the exp().
constexpr double kMaxExponent = 30.0;

// Neighbour offsets: the containing voxel first, then the 6 faces, then the 20 others.
const std::array<openvdb::Coord, 27> kOffsets = [] {
  std::array<openvdb::Coord, 27> o;
  int n = 0;
  o[n++] = openvdb::Coord(0, 0, 0);
  for (int a = 0; a < 3; ++a) {
    for (int s : {-1, 1}) {
      openvdb::Coord c(0, 0, 0);
      c[a] = s;
      o[n++] = c;
    }
  }
  for (int x = -1; x <= 1; ++x)
    for (int y = -1; y <= 1; ++y)
      for (int z = -1; z <= 1; ++z)
        if (std::abs(x) + std::abs(y) + std::abs(z) >= 2) o[n++] = openvdb::Coord(x, y, z);
  return o;
}();

// Per-chunk sums. The Hessian is kept as its 3x3 blocks (TT, TR, RR) to avoid 6x6 work per point.
struct Accum {
  double score = 0.0;
  double nvtl = 0.0;
  size_t with_cells = 0;
  Vec3 gt = Vec3::Zero(), gr = Vec3::Zero();
  Mat3 htt = Mat3::Zero(), htr = Mat3::Zero(), hrr = Mat3::Zero();

  void Add(const Accum& o) {
    score += o.score;
    nvtl += o.nvtl;
    with_cells += o.with_cells;
    gt += o.gt;
    gr += o.gr;
    htt += o.htt;
    htr += o.htr;
    hrr += o.hrr;
  }
};

// Accumulates one point's terms. x: the transformed point (map frame); y = x - c (lever arm from
// the rotation pivot). For every neighbour cell k with inverse covariance A_k:
//   a_k = A_k (x - μ_k),  s_k = -d1 exp(-d2/2 (x-μ_k)ᵀ a_k)
//   gradient  Σ_k -d2 s_k [a_k; y × a_k]                 = Jᵀ b,   b = Σ_k -d2 s_k a_k
//   Hessian   Σ_k s_k [d2² g_k g_kᵀ − d2 (JᵀA_kJ + a_k·∂²x)] = Jᵀ M J + b·∂²x
// with J = [I | −[y]×], M = Σ_k s_k (d2² a_k a_kᵀ − d2 A_k) and (b·∂²x)_ij on the rotation block
// = ½(b_i y_j + b_j y_i) − δ_ij b·y (second-order term of exp([ω]×)). Summing M and b over cells
// first makes the per-cell cost a few dozen flops (Magnusson 2009 eq. 6.12-6.13, left-perturbed).
template <typename Acc>
inline void AccumulatePoint(const NdtMap::Impl& map, Acc& acc, int num_offsets, double d1, double d2,
                            const Vec3& x, const Vec3& y, bool hess, Accum& out) {
  const openvdb::Coord base = map.CoordOf(x);
  double best = 0.0;
  bool any = false;
  Vec3 b = Vec3::Zero();
  double m00 = 0, m01 = 0, m02 = 0, m11 = 0, m12 = 0, m22 = 0;
  for (int k = 0; k < num_offsets; ++k) {
    const int32_t idx = acc.getValue(base + kOffsets[k]);
    if (idx < 0) continue;
    const NdtMap::Impl::Hot& c = map.hot[static_cast<size_t>(idx)];
    const double qx = x.x() - c.mean[0], qy = x.y() - c.mean[1], qz = x.z() - c.mean[2];
    const double ax = c.icov[0] * qx + c.icov[1] * qy + c.icov[2] * qz;
    const double ay = c.icov[1] * qx + c.icov[3] * qy + c.icov[4] * qz;
    const double az = c.icov[2] * qx + c.icov[4] * qy + c.icov[5] * qz;
    const double e = 0.5 * d2 * (qx * ax + qy * ay + qz * az);
    any = true;
    if (e > kMaxExponent) continue;
    const double s = -d1 * std::exp(-e);
    out.score += s;
    best = std::max(best, s);
    const double w = -d2 * s;
    b.x() += w * ax;
    b.y() += w * ay;
    b.z() += w * az;
    if (hess) {
      const double u = s * d2 * d2;
      m00 += u * ax * ax + w * c.icov[0];
      m01 += u * ax * ay + w * c.icov[1];
      m02 += u * ax * az + w * c.icov[2];
      m11 += u * ay * ay + w * c.icov[3];
      m12 += u * ay * az + w * c.icov[4];
      m22 += u * az * az + w * c.icov[5];
    }
  }
  if (!any) return;
  ++out.with_cells;
  out.nvtl += best;
  out.gt += b;
  out.gr += y.cross(b);
  if (!hess) return;
  Mat3 M;
  M << m00, m01, m02, m01, m11, m12, m02, m12, m22;
  const Mat3 S = Skew(y);
  const Mat3 MS = M * S;
  out.htt += M;
  out.htr -= MS;
  out.hrr -= S * MS;
  const double by = b.dot(y);
  Mat3 second = 0.5 * (b * y.transpose() + y * b.transpose());
  second.diagonal().array() -= by;
  out.hrr += second;
}

ScoreDerivatives Finish(const std::vector<Accum>& chunks) {
  Accum total;
  for (const auto& c : chunks) total.Add(c);  // index order: deterministic
  ScoreDerivatives r;
  r.score = total.score;
  r.nvtl_sum = total.nvtl;
  r.points_with_cells = total.with_cells;
  r.gradient << total.gt, total.gr;
  r.hessian.block<3, 3>(0, 0) = total.htt;
  r.hessian.block<3, 3>(0, 3) = total.htr;
  r.hessian.block<3, 3>(3, 0) = total.htr.transpose();
  r.hessian.block<3, 3>(3, 3) = 0.5 * (total.hrr + total.hrr.transpose());
  return r;
}

// Runs fn(chunk_index) for every chunk: inline for one thread, else a TBB parallel_for (inside
// the task_arena that RunWithThreads opened for the whole alignment).
void ForEachChunk(size_t num_chunks, int threads, const std::function<void(size_t)>& fn) {
  if (threads == 1 || num_chunks <= 1) {
    for (size_t i = 0; i < num_chunks; ++i) fn(i);
    return;
  }
  tbb::parallel_for(tbb::blocked_range<size_t>(0, num_chunks, 1), [&](const tbb::blocked_range<size_t>& r) {
    for (size_t i = r.begin(); i != r.end(); ++i) fn(i);
  });
}

// Runs f in an arena of `threads` threads (created once per alignment, not per evaluation).
template <typename F>
auto RunWithThreads(int threads, F&& f) {
  if (threads == 1) return f();
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  return arena.execute(std::forward<F>(f));
}

ScoreDerivatives EvaluateP2DImpl(const NdtMap& map, const Points& scan, const Vec3& pivot, const Pose& T,
                                 const NdtConfig& config, bool hess) {
  const auto& impl = map.impl();
  const ScoreConstants k = ComputeScoreConstants(map.resolution(), config.outlier_ratio);
  const int n_off = static_cast<int>(config.neighbors);
  const size_t n_chunks = (scan.size() + kChunkSize - 1) / kChunkSize;
  std::vector<Accum> chunks(n_chunks);
  const Mat3 R = T.linear();
  const Vec3 c = T * pivot;  // rotation pivot in the map frame
  ForEachChunk(n_chunks, config.num_threads, [&](size_t ci) {
    auto acc = impl.index->getConstAccessor();
    Accum a;
    const size_t end = std::min(scan.size(), (ci + 1) * kChunkSize);
    for (size_t i = ci * kChunkSize; i < end; ++i) {
      const Vec3 y = R * (scan[i] - pivot);  // lever arm about the pivot
      AccumulatePoint(impl, acc, n_off, k.d1, k.d2, y + c, y, hess, a);
    }
    chunks[ci] = a;
  });
  return Finish(chunks);
}

// D2D (Stoyanov et al. 2012): each source cell (μs, Σs) moved by T scores against the target
// cells around it with B = (RΣsRᵀ + Σt)⁻¹. The derivative of B with respect to rotation is
// neglected in the gradient and Hessian (B is refreshed at every linearization); the line search
// still increases the exact score.
ScoreDerivatives EvaluateD2DImpl(const NdtMap& map, const NdtMap& source, const Vec3& pivot, const Pose& T,
                                 const NdtConfig& config, bool hess) {
  const auto& impl = map.impl();
  const ScoreConstants k = ComputeScoreConstants(map.resolution(), config.outlier_ratio);
  const int n_off = static_cast<int>(config.neighbors);
  const auto& src = source.cells();
  const size_t n_chunks = (src.size() + kChunkSize - 1) / kChunkSize;
  std::vector<Accum> chunks(n_chunks);
  const Mat3 R = T.linear();
  const Vec3 pc = T * pivot;
  ForEachChunk(n_chunks, config.num_threads, [&](size_t ci) {
    auto acc = impl.index->getConstAccessor();
    Accum a;
    const size_t end = std::min(src.size(), (ci + 1) * kChunkSize);
    for (size_t i = ci * kChunkSize; i < end; ++i) {
      const Vec3 y = R * (src[i].mean - pivot);
      const Vec3 x = y + pc;
      const Mat3 cov_s = R * src[i].cov * R.transpose();
      const openvdb::Coord base = impl.CoordOf(x);
      double best = 0.0;
      bool any = false;
      Vec3 b = Vec3::Zero();
      Mat3 M = Mat3::Zero();
      for (int o = 0; o < n_off; ++o) {
        const int32_t idx = acc.getValue(base + kOffsets[o]);
        if (idx < 0) continue;
        const NdtCell& c = impl.cells[static_cast<size_t>(idx)];
        const Mat3 B = (cov_s + c.cov).inverse();
        const Vec3 q = x - c.mean;
        const Vec3 av = B * q;
        const double e = 0.5 * k.d2 * q.dot(av);
        any = true;
        if (e > kMaxExponent) continue;
        const double s = -k.d1 * std::exp(-e);
        a.score += s;
        best = std::max(best, s);
        b += (-k.d2 * s) * av;
        if (hess) M += s * (k.d2 * k.d2 * av * av.transpose() - k.d2 * B);
      }
      if (!any) continue;
      ++a.with_cells;
      a.nvtl += best;
      a.gt += b;
      a.gr += y.cross(b);
      if (!hess) continue;
      const Mat3 S = Skew(y);
      const Mat3 MS = M * S;
      a.htt += M;
      a.htr -= MS;
      a.hrr -= S * MS;
      Mat3 second = 0.5 * (b * y.transpose() + y * b.transpose());
      second.diagonal().array() -= b.dot(y);
      a.hrr += second;
    }
    chunks[ci] = a;
  });
  return Finish(chunks);
}

Status ValidateConfig(const NdtConfig& c) {
  const int n = static_cast<int>(c.neighbors);
  if (n != 1 && n != 7 && n != 27) return Status::InvalidArgument("ndt: neighbors must be 1, 7 or 27");
  if (!(c.outlier_ratio > 0.0 && c.outlier_ratio < 1.0)) {
    return Status::InvalidArgument("ndt: outlier_ratio must be in (0, 1)");
  }
  if (c.max_iterations < 1) return Status::InvalidArgument("ndt: max_iterations must be >= 1");
  if (!(c.translation_epsilon > 0.0) || !(c.rotation_epsilon > 0.0)) {
    return Status::InvalidArgument("ndt: epsilons must be > 0");
  }
  if (!(c.max_step_translation > 0.0) || !(c.max_step_rotation > 0.0)) {
    return Status::InvalidArgument("ndt: max steps must be > 0");
  }
  if (c.num_threads < 0) return Status::InvalidArgument("ndt: num_threads must be >= 0");
  if (!(c.degeneracy_ratio >= 0.0)) return Status::InvalidArgument("ndt: degeneracy_ratio must be >= 0");
  return Status::Ok();
}

bool PoseFinite(const Pose& T) { return T.matrix().allFinite(); }

using Evaluator = std::function<ScoreDerivatives(const Pose&, bool)>;

Vec3 Centroid(const Points& pts) {
  Vec3 s = Vec3::Zero();
  for (const auto& p : pts) s += p - pts.front();  // relative to a member: no loss at UTM scale
  return pts.front() + s / static_cast<double>(pts.size());
}

// Newton iterations with a backtracking (Armijo) line search on the score.
void Optimize(const Evaluator& eval_fn, const Vec3& pivot, const NdtConfig& config, Pose& T,
              ScoreDerivatives& ev, Alignment& out) {
  ev = eval_fn(T, true);
  if (ev.points_with_cells == 0) {
    out.reason = StopReason::kNoCorrespondences;
    out.converged = false;
    return;
  }
  out.reason = StopReason::kMaxIterations;
  out.converged = false;
  for (int it = 0; it < config.max_iterations; ++it) {
    // Ascent direction from the negated Hessian, made positive definite (modified Newton).
    Eigen::SelfAdjointEigenSolver<Mat6> es(-ev.hessian);
    Vec6 lam = es.eigenvalues();
    const double lmax = std::max(lam.cwiseAbs().maxCoeff(), 1e-12);
    // Where −H is not positive definite (away from the optimum), flip the negative curvature
    // directions (saddle-free Newton): still an ascent direction, bounded by the caps.
    for (int i = 0; i < 6; ++i) lam[i] = std::max(std::abs(lam[i]), 1e-6 * lmax);
    Vec6 step = es.eigenvectors() * (es.eigenvectors().transpose() * ev.gradient).cwiseQuotient(lam);
    const double tn = step.head<3>().norm(), rn = step.tail<3>().norm();
    double cap = 1.0;
    if (tn > config.max_step_translation) cap = std::min(cap, config.max_step_translation / tn);
    if (rn > config.max_step_rotation) cap = std::min(cap, config.max_step_rotation / rn);
    step *= cap;
    const double slope = ev.gradient.dot(step);  // > 0 for an ascent direction
    double alpha = 1.0;
    bool accepted = false;
    Pose T_try;
    ScoreDerivatives ev_try;
    for (int ls = 0; ls < 10; ++ls) {
      T_try = ApplyIncrement(T, alpha * step, pivot);
      ev_try = eval_fn(T_try, true);
      if (ev_try.points_with_cells > 0 && ev_try.score >= ev.score + 1e-4 * alpha * slope) {
        accepted = true;
        break;
      }
      alpha *= 0.5;
    }
    if (!accepted) {
      out.reason = StopReason::kNoImprovement;
      out.converged = true;
      return;
    }
    T = T_try;
    ev = ev_try;
    ++out.iterations;
    out.iteration_scores.push_back(ev.score);
    if (alpha * tn * cap < config.translation_epsilon && alpha * rn * cap < config.rotation_epsilon) {
      out.reason = StopReason::kConverged;
      out.converged = true;
      return;
    }
  }
}

// Geometric degeneracy: for each point, the thin directions of the cell it lands in (plane
// normals, pole cross-directions) give point-to-plane information Jᵀ C J with J = [I | −[y]×].
// The marginal (Schur complement) translation and rotation blocks are analysed separately, each
// by λmin/λmax (unitless within a block). This is independent of the eigenvalue floor that keeps
// NDT covariances invertible, which would otherwise lend in-plane directions ~1% information.
void FillDegeneracy(const NdtMap& map, const Points& scan, const Vec3& pivot, const Pose& T, const NdtConfig& config,
                    Alignment& out) {
  Mat3 tt = Mat3::Zero(), tr = Mat3::Zero(), rr = Mat3::Zero();
  const auto& cells = map.cells();
  for (const auto& p : scan) {
    const Vec3 y = T.linear() * (p - pivot);
    const int idx = map.Find(T * p);
    if (idx < 0) continue;
    const Mat3& C = cells[static_cast<size_t>(idx)].constraint;
    const Mat3 S = Skew(y);
    tt += C;
    tr -= C * S;
    rr -= S * C * S;
  }
  auto analyse = [](const Mat3& m, double* ratio, Vec3* weakest) {
    Eigen::SelfAdjointEigenSolver<Mat3> es(0.5 * (m + m.transpose()));
    const double mx = es.eigenvalues().maxCoeff();
    *ratio = mx > 0.0 ? std::max(es.eigenvalues()[0], 0.0) / mx : 0.0;
    *weakest = es.eigenvectors().col(0);
  };
  const Eigen::LDLT<Mat3> rr_ldlt(rr + 1e-9 * Mat3::Identity()), tt_ldlt(tt + 1e-9 * Mat3::Identity());
  double rt = 0, rrat = 0;
  Vec3 wt, wr;
  analyse(tt - tr * rr_ldlt.solve(tr.transpose()), &rt, &wt);
  analyse(rr - tr.transpose() * tt_ldlt.solve(tr), &rrat, &wr);
  out.translation_condition = rt;
  out.rotation_condition = rrat;
  out.degenerate = rt < config.degeneracy_ratio || rrat < config.degeneracy_ratio;
  out.weakest_direction.setZero();
  if (rt <= rrat) {
    out.weakest_direction.head<3>() = wt;
  } else {
    out.weakest_direction.tail<3>() = wr;
  }
}

void FillQuality(const ScoreDerivatives& ev, size_t points, Alignment& out) {
  out.score = ev.score;
  out.hessian = ev.hessian;
  out.points_with_cells = ev.points_with_cells;
  out.transform_probability = points > 0 ? ev.score / static_cast<double>(points) : 0.0;
  out.nvtl = ev.points_with_cells > 0 ? ev.nvtl_sum / static_cast<double>(ev.points_with_cells) : 0.0;
  // Laplace approximation: covariance = (−H)⁻¹ (pseudo-inverse over positive eigenvalues).
  const Mat6 info = -0.5 * (ev.hessian + ev.hessian.transpose());
  Eigen::SelfAdjointEigenSolver<Mat6> es(info);
  const Vec6 lam = es.eigenvalues();
  const double lmax = lam.maxCoeff();
  Vec6 inv = Vec6::Zero();
  for (int i = 0; i < 6; ++i) inv[i] = lam[i] > 1e-12 * std::max(lmax, 1e-300) ? 1.0 / lam[i] : 1e12;
  out.covariance = es.eigenvectors() * inv.asDiagonal() * es.eigenvectors().transpose();
}

Result<Points> FiniteOnly(const Points& scan, size_t* dropped) {
  Points pts;
  pts.reserve(scan.size());
  for (const auto& p : scan) {
    if (p.allFinite()) pts.push_back(p);
  }
  *dropped = scan.size() - pts.size();
  if (pts.empty()) return Status::InvalidArgument("ndt: the scan has no finite points");
  return pts;
}

}  // namespace

const char* StopReasonName(StopReason r) {
  switch (r) {
    case StopReason::kConverged: return "converged";
    case StopReason::kMaxIterations: return "max_iterations";
    case StopReason::kNoImprovement: return "no_improvement";
    case StopReason::kNoCorrespondences: return "no_correspondences";
  }
  return "unknown";
}

ScoreConstants ComputeScoreConstants(double resolution, double outlier_ratio) {
  // Magnusson 2009 eq. 6.8: fit -d1 exp(-d2/2 m) to the log of the Gaussian + uniform mixture.
  const double c1 = 10.0 * (1.0 - outlier_ratio);
  const double c2 = outlier_ratio / (resolution * resolution * resolution);
  const double d3 = -std::log(c2);
  const double d1 = -std::log(c1 + c2) - d3;
  const double d2 = -2.0 * std::log((-std::log(c1 * std::exp(-0.5) + c2) - d3) / d1);
  return {d1, d2};
}

Pose ApplyIncrement(const Pose& T, const Vec6& xi, const Vec3& pivot) {
  const Mat3 Rd = ExpSO3(xi.tail<3>());
  const Vec3 c = T * pivot;
  Pose out;
  out.linear() = Rd * T.linear();
  out.translation() = Rd * (T.translation() - c) + c + xi.head<3>();
  out.makeAffine();
  // Re-orthonormalize against drift over many steps.
  Eigen::Quaterniond q(out.linear());
  out.linear() = q.normalized().toRotationMatrix();
  return out;
}

Vec3 ScanCentroid(const Points& scan) { return scan.empty() ? Vec3::Zero() : Centroid(scan); }

ScoreDerivatives EvaluateP2D(const NdtMap& map, const Points& scan, const Vec3& pivot, const Pose& T,
                             const NdtConfig& config, bool with_hessian) {
  return EvaluateP2DImpl(map, scan, pivot, T, config, with_hessian);
}

static Result<Alignment> AlignImpl(const NdtPyramid& pyramid, const Points& scan, const Pose& T_init,
                                   const NdtConfig& config) {
  if (!PoseFinite(T_init)) return Status::InvalidArgument("ndt: the initial pose is not finite");
  if (pyramid.levels().empty()) return Status::InvalidArgument("ndt: the map is empty");
  Alignment out;
  HDMAP_ASSIGN_OR_RETURN(Points pts, FiniteOnly(scan, &out.points_dropped));
  out.points_used = pts.size();
  const Vec3 pivot = Centroid(pts);
  out.pivot = pivot;
  Pose T = T_init;
  ScoreDerivatives ev;
  const auto& levels = pyramid.levels();
  for (size_t li = 0; li < levels.size(); ++li) {
    const NdtMap& map = levels[li];
    const bool finest = li + 1 == levels.size();
    Points coarse;
    if (!finest && config.coarse_source_leaf_factor > 0.0) {
      coarse = VoxelDownsample(pts, map.resolution() * config.coarse_source_leaf_factor);
    }
    const Points& src = coarse.empty() ? pts : coarse;
    Alignment level;
    Optimize([&](const Pose& P, bool h) { return EvaluateP2DImpl(map, src, pivot, P, config, h); }, pivot, config,
             T, ev, level);
    out.iterations += level.iterations;
    out.iteration_scores.insert(out.iteration_scores.end(), level.iteration_scores.begin(),
                                level.iteration_scores.end());
    out.converged = level.converged;
    out.reason = level.reason;
    if (finest) {
      FillQuality(ev, src.size(), out);
      FillDegeneracy(map, src, pivot, T, config, out);
    }
  }
  out.transform = T;
  return out;
}

Result<Alignment> Align(const NdtPyramid& pyramid, const Points& scan, const Pose& T_init,
                        const NdtConfig& config) {
  HDMAP_RETURN_IF_ERROR(ValidateConfig(config));
  return RunWithThreads(config.num_threads, [&] { return AlignImpl(pyramid, scan, T_init, config); });
}

Result<Alignment> Align(const NdtMap& map, const Points& scan, const Pose& T_init, const NdtConfig& config) {
  return Align(NdtPyramid({map}), scan, T_init, config);
}

static Result<Alignment> AlignD2DImpl(const NdtMap& map, const NdtMap& source, const Pose& T_init, const NdtConfig& config) {
  if (!PoseFinite(T_init)) return Status::InvalidArgument("ndt: the initial pose is not finite");
  Alignment out;
  out.points_used = source.size();
  Points means;
  for (const auto& c : source.cells()) means.push_back(c.mean);
  const Vec3 pivot = Centroid(means);
  out.pivot = pivot;
  Pose T = T_init;
  ScoreDerivatives ev;
  Optimize([&](const Pose& P, bool h) { return EvaluateD2DImpl(map, source, pivot, P, config, h); }, pivot, config,
           T, ev, out);
  FillQuality(ev, source.size(), out);
  FillDegeneracy(map, means, pivot, T, config, out);
  out.transform = T;
  return out;
}

Result<Alignment> AlignD2D(const NdtMap& map, const NdtMap& source, const Pose& T_init, const NdtConfig& config) {
  HDMAP_RETURN_IF_ERROR(ValidateConfig(config));
  return RunWithThreads(config.num_threads, [&] { return AlignD2DImpl(map, source, T_init, config); });
}

}  // namespace hdmap::core
