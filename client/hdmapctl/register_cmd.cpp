// hdmapctl register: align a source scan to a target cloud with the NDT engine (core/ndt).
#include <chrono>
#include <cmath>
#include <iostream>
#include <sstream>

#include "cli_common.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/tools/cloud_io.hpp"

namespace hdmap::cli {
namespace {

struct RegisterOptions {
  std::string source, target, init, init_file, method = "ndt", bin_fields = "auto";
  double source_voxel = 0.5, target_voxel = 0.2;
  std::vector<double> resolutions = {3.0, 1.0};  // docs/ndt.md: as accurate as 1 m alone, 2-3x faster
  int neighbors = 7, threads = 1;
};

double Ms(std::chrono::steady_clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

Result<core::Pose> ParseInit(const std::string& s) {
  std::istringstream in(s);
  std::vector<double> v;
  std::string tok;
  while (in >> tok) {
    try {
      size_t used = 0;
      v.push_back(std::stod(tok, &used));
      if (used != tok.size() || !std::isfinite(v.back())) throw std::invalid_argument(tok);
    } catch (const std::exception&) {
      return Status::InvalidArgument("--init: not a finite number: '" + tok + "'");
    }
  }
  if (v.size() != 6) return Status::InvalidArgument("--init takes 6 numbers: \"x y z roll pitch yaw\" (m, deg)");
  const double d = M_PI / 180.0;
  return core::PoseFromXyzRpy(v[0], v[1], v[2], v[3] * d, v[4] * d, v[5] * d);
}

nlohmann::json MatrixJson(const Eigen::MatrixXd& m) {
  nlohmann::json rows = nlohmann::json::array();
  for (int r = 0; r < m.rows(); ++r) {
    nlohmann::json row = nlohmann::json::array();
    for (int c = 0; c < m.cols(); ++c) row.push_back(m(r, c));
    rows.push_back(row);
  }
  return rows;
}

int Run(const RegisterOptions& o, const GlobalOptions& g) {
  tools::CloudReadOptions ro;
  if (o.bin_fields == "xyz")
    ro.bin_fields = tools::BinFields::kXyz;
  else if (o.bin_fields == "xyzi")
    ro.bin_fields = tools::BinFields::kXyzi;
  else if (o.bin_fields != "auto")
    return UsageError("--bin-fields must be auto, xyz or xyzi");
  if (o.method != "ndt" && o.method != "d2d") return UsageError("--method must be ndt or d2d");
  if (o.neighbors != 1 && o.neighbors != 7 && o.neighbors != 27) return UsageError("--neighbors must be 1, 7 or 27");
  if (!(o.source_voxel >= 0) || !(o.target_voxel >= 0)) return UsageError("voxel sizes must be >= 0");
  for (double r : o.resolutions) {
    if (!(r > 0) || !std::isfinite(r)) return UsageError("--resolution values must be > 0");
  }
  core::Pose init = core::Pose::Identity();
  if (!o.init.empty() && !o.init_file.empty()) return UsageError("give --init or --init-file, not both");
  if (!o.init.empty()) {
    auto r = ParseInit(o.init);
    if (!r.ok()) return Fail(r.status());
    init = *r;
  } else if (!o.init_file.empty()) {
    auto r = tools::ReadMatrixFile(o.init_file);
    if (!r.ok()) return Fail(r.status());
    init = *r;
  }
  auto src = tools::ReadCloud(o.source, ro);
  if (!src.ok()) return Fail(src.status());
  auto tgt = tools::ReadCloud(o.target, ro);
  if (!tgt.ok()) return Fail(tgt.status());
  for (const auto* c : {&*src, &*tgt}) {
    if (!c->note.empty()) std::fprintf(stderr, "hdmapctl: %s\n", c->note.c_str());
  }

  const auto t0 = std::chrono::steady_clock::now();
  const core::Points target = o.target_voxel > 0 ? core::VoxelDownsample(tgt->points, o.target_voxel) : tgt->points;
  auto pyramid = core::NdtPyramid::Build(target, o.resolutions);
  if (!pyramid.ok()) return Fail(pyramid.status().WithContext("target map"));
  const core::Points source = o.source_voxel > 0 ? core::VoxelDownsample(src->points, o.source_voxel) : src->points;
  const auto t1 = std::chrono::steady_clock::now();

  core::NdtConfig cfg;
  cfg.neighbors = static_cast<core::NeighborMode>(o.neighbors);
  cfg.num_threads = o.threads;
  Result<core::Alignment> res = Status::Internal("not run");
  double align_ms = 0.0;
  if (o.method == "ndt") {
    const auto a0 = std::chrono::steady_clock::now();
    res = core::Align(*pyramid, source, init, cfg);
    align_ms = Ms(std::chrono::steady_clock::now() - a0);
  } else {
    core::NdtMapConfig mc;
    mc.resolution_m = pyramid->finest().resolution();
    auto smap = core::NdtMap::Build(source, mc);
    if (!smap.ok()) return Fail(smap.status().WithContext("source model"));
    const auto a0 = std::chrono::steady_clock::now();
    res = core::AlignD2D(pyramid->finest(), *smap, init, cfg);
    align_ms = Ms(std::chrono::steady_clock::now() - a0);
  }
  if (!res.ok()) return Fail(res.status());
  const core::Alignment& a = *res;
  if (g.json) {
    PrintJson({{"transform", MatrixJson(a.transform.matrix())},
               {"converged", a.converged},
               {"reason", core::StopReasonName(a.reason)},
               {"iterations", a.iterations},
               {"time_ms", align_ms},
               {"map_build_ms", Ms(t1 - t0)},
               {"score", a.score},
               {"transform_probability", a.transform_probability},
               {"nvtl", a.nvtl},
               {"covariance", MatrixJson(a.covariance)},
               {"degenerate", a.degenerate},
               {"points_used", a.points_used}});
  } else {
    std::cout << "converged: " << (a.converged ? "yes" : "no") << " (" << core::StopReasonName(a.reason) << ", "
              << a.iterations << " iterations, " << align_ms << " ms; map built in " << Ms(t1 - t0) << " ms)\n";
    std::cout << "T_target_source:\n" << a.transform.matrix() << "\n";
    std::cout << "score " << a.score << "  transform probability " << a.transform_probability << "  NVTL " << a.nvtl
              << "\n";
    const Eigen::VectorXd sd = a.covariance.diagonal().cwiseSqrt();
    std::cout << "std dev: t (m) " << sd.head<3>().transpose() << "  r (deg) "
              << (sd.tail<3>() * 180.0 / M_PI).transpose() << (a.degenerate ? "  DEGENERATE" : "") << "\n";
    std::cout << "points used " << a.points_used << ", dropped " << a.points_dropped << "\n";
  }
  return a.converged ? kExitOk : kExitNegative;
}

}  // namespace

void AddRegisterCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto o = std::make_shared<RegisterOptions>();
  auto* cmd = app.add_subcommand("register", "align a source scan to a target cloud with NDT");
  cmd->add_option("--source", o->source, "source cloud (.pcd, .ply, .bin)")->required();
  cmd->add_option("--target", o->target, "target cloud (.pcd, .ply, .bin)")->required();
  cmd->add_option("--init", o->init, "initial guess \"x y z roll pitch yaw\" (m, deg; R = Rz·Ry·Rx)");
  cmd->add_option("--init-file", o->init_file, "initial guess as a 4x4 row-major matrix file");
  cmd->add_option("--source-voxel", o->source_voxel, "source downsampling leaf (m, 0 = none)")->capture_default_str();
  cmd->add_option("--target-voxel", o->target_voxel, "target downsampling leaf (m, 0 = none)")->capture_default_str();
  cmd->add_option("--resolution", o->resolutions, "NDT resolution(s) (m); several = coarse to fine")
      ->capture_default_str();
  cmd->add_option("--method", o->method, "ndt (point-to-distribution) or d2d")->capture_default_str();
  cmd->add_option("--neighbors", o->neighbors, "cells scored per point: 1, 7 or 27")->capture_default_str();
  cmd->add_option("--threads", o->threads, "threads (0 = all cores)")->capture_default_str();
  cmd->add_option("--bin-fields", o->bin_fields, ".bin layout: auto, xyz or xyzi")->capture_default_str();
  cmd->callback([o, &g, exit_code] { *exit_code = Run(*o, g); });
}

}  // namespace hdmap::cli
