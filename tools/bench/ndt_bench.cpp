// hdmap-bench ndt: this NDT engine vs pcl::NormalDistributionsTransform (and PCL GICP for
// reference) on the real pairs of ../shared/data/real. Same inputs for every method: clouds
// downsampled once with the same voxel filter; targets prepared once; every timed run starts
// from fresh state otherwise.
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>
#include <pcl/registration/ndt.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <random>
#include <sstream>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/tools/cloud_io.hpp"

namespace hdmap::bench {
namespace {

using core::Pose;
constexpr double kDeg = M_PI / 180.0;

struct PairSpec {
  std::string name, source, target, reference;
  bool xyz_bin = false;
  double source_leaf = 0.5, target_leaf = 0.2, resolution_m = 1.0;
  bool outdoor = true;
  Pose init = Pose::Identity();  // absolute initial guess; if offset_init, init = ref * offset
  bool offset_init = false;
};

struct Options {
  std::string data = "../shared/data/real";
  bool json = false;
  int runs = 5;
  int starts = 50;
  int pcl_starts = 20;
  bool skip_pcl = false;
  bool skip_gicp = false;
  std::string only;
  std::vector<double> resolutions_factor = {3.0, 1.0};  // coarse-to-fine levels as multiples of the pair resolution
  int neighbors = 7;
  core::NdtMapConfig map;  // cell statistics (min points, eigenvalue floor)
  double outlier_ratio = core::NdtConfig{}.outlier_ratio;
  bool keyframes = false;       // --keyframes: every KITTI 07 keyframe pair i<j instead of the table
  double identity_prior = 0.0;  // --identity-prior: ndt_omp's covariance (see BuildTarget)
};

// The target pyramid. With --identity-prior k, k times the identity (m²) is added to each cell's
// sum of outer products before the covariance is formed: ndt_omp's VoxelGridCovariance does this
// with k = 1 (its Leaf starts cov_ at Identity and then accumulates Σxxᵀ into it), so each cell's
// covariance gains about k/n m² per axis, far more for sparse cells than dense ones. The option
// exists to reproduce ndt_omp's optimum with this engine (docs/benchmarks.md); 0 is the plain
// sample covariance that hdmap uses.
Result<core::NdtPyramid> BuildTarget(const core::Points& target, std::vector<double> res, const Options& o) {
  std::sort(res.begin(), res.end(), std::greater<>());  // coarse to fine, as NdtPyramid::Build
  std::vector<core::NdtMap> levels;
  for (double r : res) {
    core::NdtMapConfig c = o.map;
    c.resolution_m = r;
    auto stats = core::NdtMap::Accumulate(target, r);  // what NdtMap::Build accumulates
    for (auto& ks : stats) {
      for (int d : {0, 3, 5}) ks.stats.sum_sq[d] += o.identity_prior;  // the diagonal xx, yy, zz
    }
    auto m = core::NdtMap::FromStats(stats, c);
    if (!m.ok()) return m.status();
    levels.push_back(std::move(*m));
  }
  return core::NdtPyramid(std::move(levels));
}

double RotErrDeg(const Pose& a, const Pose& b) { return core::RotationAngle(a.linear(), b.linear()) / kDeg; }
double TransErr(const Pose& a, const Pose& b) { return (a.translation() - b.translation()).norm(); }
// The error's components: the rotation vector of R_ref^T R_est (source axes, degrees) and the
// translation difference (target axes, m), for telling which direction a pair leaves free.
std::vector<double> RotErrVecDeg(const Pose& est, const Pose& ref) {
  const Eigen::AngleAxisd aa(ref.linear().transpose() * est.linear());
  const core::Vec3 v = aa.axis() * aa.angle() / kDeg;
  return {v.x(), v.y(), v.z()};
}
std::vector<double> TransErrVec(const Pose& est, const Pose& ref) {
  const core::Vec3 d = est.translation() - ref.translation();
  return {d.x(), d.y(), d.z()};
}

pcl::PointCloud<pcl::PointXYZ>::Ptr ToPcl(const core::Points& pts) {
  auto c = std::make_shared<pcl::PointCloud<pcl::PointXYZ>>();
  c->reserve(pts.size());
  for (const auto& p : pts) {
    c->push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z())));
  }
  return c;
}

constexpr const char* kKitti07Dir = "koide3_gtsam_points/kitti_07_dump";
std::string Kitti07Scan(int k) { return std::string(kKitti07Dir) + "/00000" + std::to_string(k) + "/points.bin"; }

// KITTI 07 keyframe j registered into keyframe i: outdoor preprocessing, and the baselines' start
// (the reference composed with a fixed offset). The reference file exists for adjacent keyframes
// (j = i + 1); --keyframes derives the others from graph.txt.
PairSpec Kitti07Pair(int i, int j) {
  const std::string ij = std::to_string(i) + "_" + std::to_string(j);
  PairSpec k{"kitti07_" + ij, Kitti07Scan(j), Kitti07Scan(i), "references/kitti07_T_" + ij + "_graph.txt"};
  k.xyz_bin = true;
  k.offset_init = true;
  k.init = core::PoseFromXyzRpy(0.5, -0.3, 0.1, 1 * kDeg, -1 * kDeg, 3 * kDeg);
  return k;
}

std::vector<PairSpec> Pairs() {
  std::vector<PairSpec> v;
  v.push_back(
      {"hdl32e", "koide3_ndt_omp/251371071.pcd", "koide3_ndt_omp/251370668.pcd", "koide3_fast_gicp/relative.txt"});
  PairSpec room{"room", "pcl_data/room_scan2.pcd", "pcl_data/room_scan1.pcd",
                "references/room_scan2_to_1_gicp_ref.txt"};
  room.source_leaf = 0.2;
  room.target_leaf = 0.05;
  room.outdoor = false;
  room.init = core::PoseFromXyzRpy(1.79387, 0.720047, 0, 0, 0, 0.6931);
  v.push_back(room);
  PairSpec k00{"kitti00_0_1", "koide3_gtsam_points/kitti_00/000001.bin", "koide3_gtsam_points/kitti_00/000000.bin",
               "references/kitti00_T_0_1_gicp_ref.txt"};
  k00.xyz_bin = true;
  v.push_back(k00);
  for (int i = 0; i < 4; ++i) v.push_back(Kitti07Pair(i, i + 1));
  return v;
}

struct PclNdt {
  pcl::NormalDistributionsTransform<pcl::PointXYZ, pcl::PointXYZ> ndt;
  pcl::PointCloud<pcl::PointXYZ>::Ptr source;
  // The configuration that converges on PCL 1.13 (it compares the squared step with epsilon).
  PclNdt(const pcl::PointCloud<pcl::PointXYZ>::Ptr& target, const pcl::PointCloud<pcl::PointXYZ>::Ptr& src, double res)
      : source(src) {
    ndt.setTransformationEpsilon(1e-4);
    ndt.setStepSize(0.1);
    ndt.setResolution(static_cast<float>(res));
    ndt.setMaximumIterations(35);
    ndt.setInputTarget(target);
  }
  Pose Align(const Pose& init, int* iterations) {
    ndt.setInputSource(source);
    pcl::PointCloud<pcl::PointXYZ> out;
    ndt.align(out, init.matrix().cast<float>());
    if (iterations) *iterations = ndt.getFinalNumIteration();
    Pose T;
    T.matrix() = ndt.getFinalTransformation().cast<double>();
    return T;
  }
};

// Uniform perturbation: ±2 m x/y, ±0.5 m z, ±10° yaw, ±2° roll/pitch, applied in the source frame.
std::vector<Pose> Perturbations(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> xy(-2, 2), z(-0.5, 0.5), yaw(-10 * kDeg, 10 * kDeg), rp(-2 * kDeg, 2 * kDeg);
  std::vector<Pose> v;
  for (int i = 0; i < n; ++i) {
    const double a = xy(rng), b = xy(rng), c = z(rng), r = rp(rng), p = rp(rng), y = yaw(rng);
    v.push_back(core::PoseFromXyzRpy(a, b, c, r, p, y));
  }
  return v;
}

// PCL GICP as the table runs it (reference only): max correspondence 1 m, 64 iterations, eps 1e-6.
struct PclGicp {
  pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp;
  pcl::PointCloud<pcl::PointXYZ>::Ptr source;
  PclGicp(const core::Points& target, const core::Points& src) : source(ToPcl(src)) {
    gicp.setInputTarget(ToPcl(target));
    gicp.setMaxCorrespondenceDistance(1.0);
    gicp.setMaximumIterations(64);
    gicp.setTransformationEpsilon(1e-6);
  }
  Pose Align(const Pose& init) {
    gicp.setInputSource(source);
    pcl::PointCloud<pcl::PointXYZ> out;
    gicp.align(out, init.matrix().cast<float>());
    Pose T;
    T.matrix() = gicp.getFinalTransformation().cast<double>();
    return T;
  }
};

bool Success(const Pose& est, const Pose& ref) { return TransErr(est, ref) < 0.1 && RotErrDeg(est, ref) < 0.5; }

// --keyframes: how well does the data pin down each KITTI 07 keyframe's pose? Every pair i<j of
// the five keyframes is registered (source j into target i, the table's preprocessing and start
// offset) by this engine and PCL GICP (PCL NDT too unless --skip-pcl). Each result i→4 implies a
// pose for keyframe 4, anchored at graph.txt's pose of i; the spread of those poses over i and
// over methods measures how well keyframe 4's orientation is determined, which bounds how
// precisely graph.txt's relative poses can grade a single pair.
// One graph.txt line, "vN x y z qx qy qz qw"; false if it does not parse.
bool PoseFromGraphLine(const std::string& line, Pose* T) {
  std::istringstream in(line);
  std::string name;
  double x, y, z, qx, qy, qz, qw;
  if (!(in >> name >> x >> y >> z >> qx >> qy >> qz >> qw)) return false;
  *T = Pose::Identity();
  T->linear() = Eigen::Quaterniond(qw, qx, qy, qz).normalized().toRotationMatrix();
  T->translation() = core::Vec3(x, y, z);
  return true;
}

int RunKeyframes(const Options& o) {
  const std::string dir = o.data + "/" + kKitti07Dir;
  std::ifstream graph(dir + "/graph.txt");
  std::vector<Pose> V;
  for (std::string line; std::getline(graph, line);) {
    Pose T;
    if (line.empty()) continue;
    if (!PoseFromGraphLine(line, &T)) {
      std::fprintf(stderr, "hdmap-bench ndt --keyframes: bad line in %s/graph.txt: %s\n", dir.c_str(), line.c_str());
      return 3;
    }
    V.push_back(T);
  }
  if (V.size() != 5) {
    std::fprintf(stderr, "hdmap-bench ndt --keyframes: cannot read 5 poses from %s/graph.txt\n", dir.c_str());
    return 3;
  }
  const PairSpec spec = Kitti07Pair(0, 1);  // the preprocessing and start of every keyframe pair
  tools::CloudReadOptions ro;
  ro.bin_fields = tools::BinFields::kXyz;
  std::vector<core::Points> targets, sources;  // each keyframe downsampled as a target and as a source
  for (int k = 0; k < 5; ++k) {
    auto c = tools::ReadCloud(o.data + "/" + Kitti07Scan(k), ro);
    if (!c.ok()) {
      std::fprintf(stderr, "hdmap-bench ndt --keyframes: %s\n", c.status().ToString().c_str());
      return 3;
    }
    targets.push_back(core::VoxelDownsample(c->points, spec.target_leaf));
    sources.push_back(core::VoxelDownsample(c->points, spec.source_leaf));
  }
  core::NdtConfig cfg;
  cfg.neighbors = static_cast<core::NeighborMode>(o.neighbors);
  cfg.outlier_ratio = o.outlier_ratio;
  std::vector<std::string> methods = {"ours", "pcl_gicp"};
  if (!o.skip_pcl) methods.push_back("pcl_ndt");
  // est[m][i][j]: method m's T_i_j
  std::map<std::string, std::map<std::pair<int, int>, Pose>> est;
  nlohmann::json pairs = nlohmann::json::array();
  if (!o.json)
    std::printf("%-6s %6s  %-8s %28s %9s %8s\n", "pair", "dist_m", "method", "rot err (rx ry rz, deg)", "rot_deg",
                "trans_cm");
  for (int i = 0; i < 5; ++i) {
    const core::Points& target = targets[i];
    std::vector<double> res;
    for (double f : o.resolutions_factor) res.push_back(f * spec.resolution_m);
    auto pyr = BuildTarget(target, res, o);
    if (!pyr.ok()) return 3;
    for (int j = i + 1; j < 5; ++j) {
      const core::Points& source = sources[j];
      const Pose T_ref = V[i].inverse() * V[j];
      const Pose init = T_ref * spec.init;
      for (const auto& m : methods) {
        Pose T = init;
        if (m == "ours") {
          auto a = core::Align(*pyr, source, init, cfg);
          if (a.ok()) T = a->transform;
        } else if (m == "pcl_ndt") {
          PclNdt pcl(ToPcl(target), ToPcl(source), spec.resolution_m);
          T = pcl.Align(init, nullptr);
        } else {
          T = PclGicp(target, source).Align(init);
        }
        est[m][{i, j}] = T;
        const auto ev = RotErrVecDeg(T, T_ref);
        const double dist = T_ref.translation().norm();
        pairs.push_back({{"target", i},
                         {"source", j},
                         {"method", m},
                         {"distance_m", dist},
                         {"rot_err_deg", RotErrDeg(T, T_ref)},
                         {"rot_err_xyz_deg", ev},
                         {"trans_err_m", TransErr(T, T_ref)}});
        if (!o.json) {
          std::printf("%d->%d  %6.1f  %-8s %9.3f %9.3f %9.3f %9.3f %8.1f\n", i, j, dist, m.c_str(), ev[0], ev[1], ev[2],
                      RotErrDeg(T, T_ref), 100 * TransErr(T, T_ref));
          std::fflush(stdout);
        }
      }
    }
  }
  // Keyframe 4's orientation implied by each i→4 result, against graph.txt's, in keyframe 4's axes;
  // per method, the span of those four orientations (max - min per axis).
  nlohmann::json via = nlohmann::json::array();
  nlohmann::json spans = nlohmann::json::object();
  if (!o.json) {
    std::printf(
        "keyframe 4's orientation implied by i->4 (anchored at graph.txt's pose i) minus graph.txt's "
        "(rx ry rz, deg, keyframe-4 axes):\n");
  }
  for (const auto& m : methods) {
    core::Vec3 lo = core::Vec3::Constant(1e9), hi = -lo;
    for (int i = 0; i < 4; ++i) {
      const Pose V4 = V[i] * est[m][{i, 4}];
      const auto d = RotErrVecDeg(V4, V[4]);
      const core::Vec3 v(d[0], d[1], d[2]);
      lo = lo.cwiseMin(v);
      hi = hi.cwiseMax(v);
      via.push_back({{"method", m}, {"via", i}, {"rot_diff_xyz_deg", d}});
      if (!o.json) std::printf("  %-8s via %d: %7.3f %7.3f %7.3f\n", m.c_str(), i, d[0], d[1], d[2]);
    }
    const core::Vec3 span = hi - lo;
    spans[m] = {span.x(), span.y(), span.z()};
    if (!o.json) std::printf("  %-8s span:  %7.3f %7.3f %7.3f\n", m.c_str(), span.x(), span.y(), span.z());
  }
  if (o.json)
    std::cout << nlohmann::json{{"pairs", pairs}, {"keyframe4", via}, {"keyframe4_span_deg", spans}}.dump()
              << std::endl;
  return 0;
}

int Run(const Options& o) {
  if (!(o.identity_prior >= 0.0) || !std::isfinite(o.identity_prior)) {
    std::fprintf(stderr, "hdmap-bench ndt: --identity-prior must be a finite number >= 0\n");
    return 2;
  }
  if (o.keyframes) return RunKeyframes(o);
  if (!std::filesystem::exists(o.data + "/README.md")) {
    std::fprintf(stderr, "hdmap-bench ndt: no real data at %s (pass --data DIR)\n", o.data.c_str());
    return 3;
  }
  nlohmann::json pairs = nlohmann::json::array();
  if (!o.json) {
    std::printf("%-13s %7s %7s %5s %8s %8s %7s %8s %8s %8s %8s %7s %7s %8s %8s\n", "pair", "ours_ms", "ours2_ms",
                "iter", "pcl_ms", "speedup", "rot_deg", "trans_m", "pcl_rot", "pcl_tr", "gicp_ms", "gicp_r", "gicp_t",
                "success", "pcl_succ");
  }
  for (const auto& spec : Pairs()) {
    if (!o.only.empty() && spec.name != o.only) continue;
    tools::CloudReadOptions ro;
    if (spec.xyz_bin) ro.bin_fields = tools::BinFields::kXyz;
    auto src = tools::ReadCloud(o.data + "/" + spec.source, ro);
    auto tgt = tools::ReadCloud(o.data + "/" + spec.target, ro);
    auto ref = tools::ReadMatrixFile(o.data + "/" + spec.reference);
    if (!src.ok() || !tgt.ok() || !ref.ok()) {
      std::fprintf(stderr, "hdmap-bench ndt: %s: cannot read inputs: %s %s %s\n", spec.name.c_str(),
                   src.status().ToString().c_str(), tgt.status().ToString().c_str(), ref.status().ToString().c_str());
      return 3;
    }
    const Pose T_ref = *ref;
    const Pose init = spec.offset_init ? T_ref * spec.init : spec.init;
    const core::Points source = core::VoxelDownsample(src->points, spec.source_leaf);
    const core::Points target = core::VoxelDownsample(tgt->points, spec.target_leaf);

    std::vector<double> res;
    for (double f : o.resolutions_factor) res.push_back(f * spec.resolution_m);
    auto pyr = BuildTarget(target, res, o);
    if (!pyr.ok()) {
      std::fprintf(stderr, "%s: %s\n", spec.name.c_str(), pyr.status().ToString().c_str());
      return 3;
    }
    core::NdtConfig cfg;
    cfg.neighbors = static_cast<core::NeighborMode>(o.neighbors);
    cfg.outlier_ratio = o.outlier_ratio;
    std::vector<double> t1, t2;
    core::Alignment a;
    for (int r = 0; r < o.runs; ++r) {
      cfg.num_threads = 1;
      t1.push_back(TimeMs([&] { a = *core::Align(*pyr, source, init, cfg); }));
      cfg.num_threads = 2;
      t2.push_back(TimeMs([&] { (void)core::Align(*pyr, source, init, cfg); }));
    }
    cfg.num_threads = 1;
    int ok = 0;
    const auto perts = Perturbations(o.starts, 42);
    for (const auto& d : perts) {
      auto r = core::Align(*pyr, source, T_ref * d, cfg);
      if (r.ok() && Success(r->transform, T_ref)) ++ok;
    }
    const double success = static_cast<double>(ok) / static_cast<double>(perts.size());

    double pcl_ms = 0, pcl_rot = 0, pcl_tr = 0, pcl_success = 0;
    int pcl_iters = 0;
    if (!o.skip_pcl) {
      PclNdt pcl(ToPcl(target), ToPcl(source), spec.resolution_m);
      std::vector<double> tp;
      Pose Tp;
      for (int r = 0; r < o.runs; ++r) tp.push_back(TimeMs([&] { Tp = pcl.Align(init, &pcl_iters); }));
      pcl_ms = Median(tp);
      pcl_rot = RotErrDeg(Tp, T_ref);
      pcl_tr = TransErr(Tp, T_ref);
      int pok = 0;
      const auto pp = Perturbations(o.pcl_starts, 42);
      for (const auto& d : pp) pok += Success(pcl.Align(T_ref * d, nullptr), T_ref) ? 1 : 0;
      pcl_success = static_cast<double>(pok) / static_cast<double>(pp.size());
    }
    double gicp_ms = 0, gicp_rot = 0, gicp_tr = 0;
    if (!o.skip_gicp) {
      PclGicp gicp(target, source);
      Pose Tg;
      gicp_ms = TimeMs([&] { Tg = gicp.Align(init); });
      gicp_rot = RotErrDeg(Tg, T_ref);
      gicp_tr = TransErr(Tg, T_ref);
    }
    const double ours = Median(t1), ours2 = Median(t2);
    nlohmann::json j = {{"name", spec.name},
                        {"ours_ms", ours},
                        {"ours_ms_2threads", ours2},
                        {"thread_scaling", ours / ours2},
                        {"iterations", a.iterations},
                        {"converged", a.converged},
                        {"pcl_ms", pcl_ms},
                        {"pcl_iterations", pcl_iters},
                        {"speedup", pcl_ms > 0 ? pcl_ms / ours : 0.0},
                        {"rot_err_deg", RotErrDeg(a.transform, T_ref)},
                        {"trans_err_m", TransErr(a.transform, T_ref)},
                        {"rot_err_xyz_deg", RotErrVecDeg(a.transform, T_ref)},
                        {"trans_err_xyz_m", TransErrVec(a.transform, T_ref)},
                        {"pcl_rot_err_deg", pcl_rot},
                        {"pcl_trans_err_m", pcl_tr},
                        {"gicp_ms", gicp_ms},
                        {"gicp_rot_err_deg", gicp_rot},
                        {"gicp_trans_err_m", gicp_tr},
                        {"success_rate", success},
                        {"pcl_success_rate", pcl_success},
                        {"outdoor", spec.outdoor},
                        {"source_points", source.size()},
                        {"degenerate", a.degenerate},
                        {"nvtl", a.nvtl}};
    pairs.push_back(j);
    if (!o.json) {
      std::printf("%-13s %7.1f %7.1f %5d %8.1f %7.1fx %7.3f %8.4f %8.3f %8.4f %8.1f %7.3f %7.4f %7.0f%% %7.0f%%\n",
                  spec.name.c_str(), ours, ours2, a.iterations, pcl_ms, pcl_ms > 0 ? pcl_ms / ours : 0.0,
                  RotErrDeg(a.transform, T_ref), TransErr(a.transform, T_ref), pcl_rot, pcl_tr, gicp_ms, gicp_rot,
                  gicp_tr, 100 * success, 100 * pcl_success);
      std::fflush(stdout);
    }
  }
  std::vector<double> speedups;
  for (const auto& p : pairs) speedups.push_back(p["speedup"].get<double>());
  nlohmann::json out = {{"pairs", pairs}, {"median_speedup", Median(speedups)}};
  if (o.json) {
    std::cout << out.dump() << std::endl;
  } else {
    std::printf("median speedup vs PCL NDT (1 thread each): %.1fx\n", Median(speedups));
  }
  return 0;
}

}  // namespace

void AddNdtBench(CLI::App& app) {
  auto o = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("ndt", "NDT engine vs PCL NDT (and PCL GICP) on the real pairs");
  cmd->add_option("--data", o->data, "the real-data folder (../shared/data/real)")->capture_default_str();
  cmd->add_flag("--json", o->json, "print one JSON object");
  cmd->add_option("--runs", o->runs, "timed runs per method (median)")->capture_default_str();
  cmd->add_option("--starts", o->starts, "perturbed starts for our success rate")->capture_default_str();
  cmd->add_option("--pcl-starts", o->pcl_starts, "perturbed starts for PCL's success rate")->capture_default_str();
  cmd->add_flag("--skip-pcl", o->skip_pcl, "do not run PCL NDT");
  cmd->add_flag("--skip-gicp", o->skip_gicp, "do not run PCL GICP");
  cmd->add_option("--only", o->only, "run one pair by name");
  cmd->add_option("--levels", o->resolutions_factor, "resolution levels as multiples of the pair's resolution")
      ->capture_default_str();
  cmd->add_option("--neighbors", o->neighbors, "1, 7 or 27")->capture_default_str();
  cmd->add_flag("--keyframes", o->keyframes,
                "register every KITTI 07 keyframe pair i<j (ours, PCL GICP, PCL NDT) and show how well keyframe 4's "
                "pose is determined");
  cmd->add_option("--identity-prior", o->identity_prior,
                  "add this x identity (m^2) to each target cell's sum of outer products (ndt_omp does 1)")
      ->capture_default_str();
  cmd->add_option("--outlier-ratio", o->outlier_ratio, "NdtConfig::outlier_ratio")->capture_default_str();
  cmd->add_option("--min-points", o->map.min_points, "NdtMapConfig::min_points")->capture_default_str();
  cmd->add_option("--eigen-floor", o->map.eigenvalue_floor_ratio, "NdtMapConfig::eigenvalue_floor_ratio")
      ->capture_default_str();
  cmd->callback([o] { g_exit_code = Run(*o); });
}

}  // namespace hdmap::bench
