// hdmap-bench codec: the tile codec's size, speed and accuracy, side by side with the usual
// formats for the same NDT cells: raw packed floats, OpenVDB's own .vdb (Blosc), PCD
// binary_compressed, and the exact profile.
#include <openvdb/openvdb.h>
#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "hdmap/tools/import/map_dir.hpp"

namespace hdmap::bench {
namespace {

using core::Pose;
using core::Tile;
using core::TileKey;
namespace fs = std::filesystem;

struct CodecOptions {
  std::string data = "../shared/data/real";
  double sim_length_m = 1000;  // the simulated map's route length; 0: no simulated map
  uint64_t sim_seed = 3;
  std::vector<std::string> map_dirs;  // further map directories to measure
  bool json = false;
  int runs = 5;
  codec::CompactConfig compact;
};

struct BenchMap {
  std::string name;
  std::map<TileKey, Tile> tiles;
  size_t source_points = 0;
  std::vector<std::pair<core::Points, Pose>> scans;  // scans (sensor frame) with reference poses
};

Result<BenchMap> Kitti07Map(const std::string& dir) {
  BenchMap m;
  m.name = "kitti07_keyframes";
  std::ifstream g(dir + "/koide3_gtsam_points/kitti_07_dump/graph.txt");
  if (!g) return Status::NotFound("no kitti_07_dump/graph.txt under " + dir);
  std::string line;
  int i = 0;
  while (std::getline(g, line) && i < 5) {
    std::istringstream ls(line);
    std::string tag;
    double x, y, z, qx, qy, qz, qw;
    if (!(ls >> tag >> x >> y >> z >> qx >> qy >> qz >> qw)) continue;
    Pose T = Pose::Identity();
    T.linear() = Eigen::Quaterniond(qw, qx, qy, qz).normalized().toRotationMatrix();
    T.translation() = core::Vec3(x, y, z);
    tools::CloudReadOptions ro;
    ro.bin_fields = tools::BinFields::kXyz;
    char name[64];
    std::snprintf(name, sizeof(name), "/koide3_gtsam_points/kitti_07_dump/%06d/points.bin", i);
    HDMAP_ASSIGN_OR_RETURN(tools::Cloud c, tools::ReadCloud(dir + name, ro));
    m.source_points += c.points.size();
    core::InsertIntoTiles(core::Transformed(T, c.points), "kitti07", {}, &m.tiles);
    m.scans.push_back({core::VoxelDownsample(c.points, 0.5), T});
    ++i;
  }
  if (i == 0) return Status::NotFound("graph.txt has no poses");
  return m;
}

// A map directory's tiles; source points = points inserted (every point lands in one cell per layer).
Result<BenchMap> MapDirMap(const std::string& dir, const std::string& name) {
  HDMAP_ASSIGN_OR_RETURN(tools::MapDir md, tools::MapDir::Open(dir));
  HDMAP_ASSIGN_OR_RETURN(std::vector<Tile> tiles, md.LoadAllTiles());
  if (tiles.empty()) return Status::NotFound("map directory " + dir + " has no tiles");
  BenchMap m;
  m.name = name;
  for (auto& t : tiles) {
    for (const auto& c : t.SortedCells(0)) m.source_points += c.stats.count;
    const TileKey k = t.key();
    m.tiles.emplace(k, std::move(t));
  }
  return m;
}

// The large simulated map: a base drive of the simulator (64 beams, true poses) built into a map
// directory as `make demo` does, through the sibling hdmapctl (sim + map build).
Result<BenchMap> SimMap(const CodecOptions& o, const fs::path& work) {
  const std::string ctl = SelfDir() + "../../client/hdmapctl";
  if (!fs::exists(ctl)) return Status::NotFound("no " + ctl + " (build the client)");
  const std::string w = work.string();
  const std::string cmd =
      "'" + ctl + "' sim --scenario base --seed " + std::to_string(o.sim_seed) + " --length-m " +
      std::to_string(o.sim_length_m) + " --beams 64 --log-poses --out '" + w + "/base' > '" + w + "/sim.txt' && '" +
      ctl + "' map build --log '" + w + "/base/log.hdlog' --out '" + w + "/basemap' --pose-source log --projector '" +
      w + "/base/map_projector_info.yaml' --map-id sim --voxel 0.1 --min-range 2 --no-sync > '" + w + "/build.txt'";
  if (std::system(cmd.c_str()) != 0) return Status::Internal("simulated map: failed: " + cmd);
  char name[64];
  std::snprintf(name, sizeof(name), "sim_%.0fm_seed%llu", o.sim_length_m, static_cast<unsigned long long>(o.sim_seed));
  return MapDirMap(w + "/basemap", name);
}

size_t VdbBytes(const std::map<TileKey, Tile>& tiles, const fs::path& tmp, uint32_t min_count) {
  // The same NDT cells as OpenVDB grids of the standard types (mean Vec3S, covariance as two
  // Vec3S grids, count Int32) per layer, written with OpenVDB's Blosc + active-mask compression.
  openvdb::initialize();
  openvdb::GridPtrVec grids;
  const auto& cfg = tiles.begin()->second.config();
  for (size_t li = 0; li < cfg.ndt_resolutions.size(); ++li) {
    const double res = cfg.ndt_resolutions[li];
    auto mean = openvdb::Vec3SGrid::create(), diag = openvdb::Vec3SGrid::create(), off = openvdb::Vec3SGrid::create();
    auto count = openvdb::Int32Grid::create();
    for (auto* g : std::initializer_list<openvdb::GridBase*>{mean.get(), diag.get(), off.get(), count.get()}) {
      g->setTransform(openvdb::math::Transform::createLinearTransform(res));
    }
    auto am = mean->getAccessor();
    auto ad = diag->getAccessor();
    auto ao = off->getAccessor();
    auto ac = count->getAccessor();
    for (const auto& [k, t] : tiles) {
      for (const auto& c : t.SortedCells(li)) {
        if (c.stats.count < min_count) continue;
        const openvdb::Coord xyz(c.key.x(), c.key.y(), c.key.z());
        const core::Vec3 mu = (c.key.cast<double>() + core::Vec3::Constant(0.5)) * res + c.stats.Mean();
        const core::Mat3 cv = c.stats.Covariance();
        am.setValue(xyz, openvdb::Vec3s(float(mu.x()), float(mu.y()), float(mu.z())));
        ad.setValue(xyz, openvdb::Vec3s(float(cv(0, 0)), float(cv(1, 1)), float(cv(2, 2))));
        ao.setValue(xyz, openvdb::Vec3s(float(cv(0, 1)), float(cv(0, 2)), float(cv(1, 2))));
        ac.setValue(xyz, static_cast<int32_t>(c.stats.count));
      }
    }
    for (auto& g : std::initializer_list<openvdb::GridBase::Ptr>{mean, diag, off, count}) {
      g->setName("layer" + std::to_string(li) + "_" + std::to_string(grids.size()));
      grids.push_back(g);
    }
  }
  const fs::path p = tmp / "map.vdb";
  openvdb::io::File f(p.string());
  f.setCompression(openvdb::io::COMPRESS_BLOSC | openvdb::io::COMPRESS_ACTIVE_MASK);
  f.write(grids);
  f.close();
  return fs::file_size(p);
}

size_t PcdBytes(const std::map<TileKey, Tile>& tiles, const fs::path& tmp, uint32_t min_count) {
  // Cells as points with fields x y z cxx cxy cxz cyy cyz czz count (float32), binary_compressed.
  pcl::PCLPointCloud2 cloud;
  const char* names[] = {"x", "y", "z", "cxx", "cxy", "cxz", "cyy", "cyz", "czz", "count"};
  for (int i = 0; i < 10; ++i) {
    pcl::PCLPointField f;
    f.name = names[i];
    f.offset = static_cast<uint32_t>(4 * i);
    f.datatype = pcl::PCLPointField::FLOAT32;
    f.count = 1;
    cloud.fields.push_back(f);
  }
  cloud.point_step = 40;
  std::vector<float> v;
  const auto& cfg = tiles.begin()->second.config();
  for (size_t li = 0; li < cfg.ndt_resolutions.size(); ++li) {
    const double res = cfg.ndt_resolutions[li];
    for (const auto& [k, t] : tiles) {
      for (const auto& c : t.SortedCells(li)) {
        if (c.stats.count < min_count) continue;
        const core::Vec3 mu = (c.key.cast<double>() + core::Vec3::Constant(0.5)) * res + c.stats.Mean();
        const core::Mat3 cv = c.stats.Covariance();
        for (double x : {mu.x(), mu.y(), mu.z(), cv(0, 0), cv(0, 1), cv(0, 2), cv(1, 1), cv(1, 2), cv(2, 2),
                         double(c.stats.count)}) {
          v.push_back(static_cast<float>(x));
        }
      }
    }
  }
  cloud.width = static_cast<uint32_t>(v.size() / 10);
  cloud.height = 1;
  cloud.row_step = cloud.width * cloud.point_step;
  cloud.is_dense = true;
  cloud.data.resize(v.size() * 4);
  std::memcpy(cloud.data.data(), v.data(), cloud.data.size());
  const fs::path p = tmp / "cells.pcd";
  pcl::PCDWriter w;
  w.writeBinaryCompressed(p.string(), cloud);
  return fs::file_size(p);
}

nlohmann::json Measure(const BenchMap& m, const CodecOptions& o) {
  size_t cells = 0, cells_all = 0, compact_bytes = 0, exact_bytes = 0;
  std::vector<size_t> layer_cells, layer_bytes;  // compact, per layer (block bytes: keys + cells)
  std::vector<double> layer_res;
  std::vector<std::string> compact_blobs;
  std::vector<double> enc_ms, dec_ms;
  codec::EncodeOptions ec;
  ec.profile = codec::Profile::kCompact;
  ec.compact = o.compact;
  ec.map_id = m.name;
  codec::EncodeOptions ee;
  ee.profile = codec::Profile::kExact;
  for (const auto& [k, t] : m.tiles) {
    compact_blobs.push_back(*codec::EncodeTile(t, ec));
    compact_bytes += compact_blobs.back().size();
    exact_bytes += codec::EncodeTile(t, ee)->size();
    auto h = codec::ReadHeader(compact_blobs.back());
    for (const auto& l : h->layers) cells += l.cells;
    if (layer_cells.empty()) {
      layer_cells.assign(h->layers.size(), 0);
      layer_bytes.assign(h->layers.size(), 0);
      for (const auto& l : h->layers) layer_res.push_back(l.resolution_m);
    }
    for (size_t li = 0; li < h->layers.size() && li < layer_cells.size(); ++li) {
      layer_cells[li] += h->layers[li].cells;
      layer_bytes[li] += h->layers[li].bytes;
    }
    for (size_t li = 0; li < t.num_layers(); ++li) cells_all += t.NumCells(li);
  }
  // Each sample repeats the whole map enough times to last ≥ 50 ms (a small map takes a few ms:
  // too short for this shared machine's timer noise); per-pass times are reported.
  const auto encode_all = [&] {
    for (const auto& [k, t] : m.tiles) (void)codec::EncodeTile(t, ec);
  };
  const auto decode_all = [&] {
    for (const auto& b : compact_blobs) (void)codec::DecodeTile(b);
  };
  const int enc_reps = std::max(1, static_cast<int>(std::ceil(50.0 / std::max(TimeMs(encode_all), 0.01))));
  const int dec_reps = std::max(1, static_cast<int>(std::ceil(50.0 / std::max(TimeMs(decode_all), 0.01))));
  for (int r = 0; r < o.runs; ++r) {
    enc_ms.push_back(TimeMs([&] {
                       for (int i = 0; i < enc_reps; ++i) encode_all();
                     }) /
                     enc_reps);
    dec_ms.push_back(TimeMs([&] {
                       for (int i = 0; i < dec_reps; ++i) decode_all();
                     }) /
                     dec_reps);
  }
  // Accuracy: decoded compact vs exact, per cell.
  double pos_err = 0, cov_err = 0;
  size_t n = 0;
  std::map<TileKey, Tile> decoded;
  for (const auto& b : compact_blobs) {
    auto d = codec::DecodeTile(b);
    decoded.emplace(d->tile.key(), std::move(d->tile));
  }
  for (const auto& [k, t] : m.tiles) {
    const Tile& dt = decoded.at(k);
    for (size_t li = 0; li < t.num_layers(); ++li) {
      for (const auto& c : t.SortedCells(li)) {
        if (c.stats.count < o.compact.min_count) continue;
        const auto* s = dt.FindStats(li, c.key);
        if (!s) continue;
        pos_err += (s->Mean() - c.stats.Mean()).norm();
        const core::Mat3 a = c.stats.Covariance();
        cov_err += (a - s->Covariance()).norm() / std::max(a.norm(), 1e-12);
        ++n;
      }
    }
  }
  // Registration of the same scans against the exact and the decoded map (finest layer).
  std::vector<const Tile*> te, td;
  for (const auto& [k, t] : m.tiles) te.push_back(&t);
  for (const auto& [k, t] : decoded) td.push_back(&t);
  const size_t fine = m.tiles.begin()->second.num_layers() - 1;
  auto me = core::NdtMapFromTiles(te, fine), md = core::NdtMapFromTiles(td, fine);
  auto ce = core::NdtMapFromTiles(te, 0), cd = core::NdtMapFromTiles(td, 0);
  double reg_m = 0, reg_deg = 0;
  if (me.ok() && md.ok() && ce.ok() && cd.ok()) {
    const core::NdtPyramid pe({*ce, *me}), pd({*cd, *md});
    for (const auto& [scan, T] : m.scans) {
      const Pose init = T * core::PoseFromXyzRpy(0.3, -0.2, 0.1, 0.01, -0.01, 0.02);
      auto a = core::Align(pe, scan, init), b = core::Align(pd, scan, init);
      if (!a.ok() || !b.ok()) continue;
      reg_m = std::max(reg_m, (a->transform.translation() - b->transform.translation()).norm());
      reg_deg = std::max(reg_deg, core::RotationAngle(a->transform.linear(), b->transform.linear()) * 180 / M_PI);
    }
  }
  const fs::path tmp = fs::temp_directory_path() / ("hdmap-codec-bench-" + std::to_string(::getpid()));
  fs::create_directories(tmp);
  const size_t vdb = VdbBytes(m.tiles, tmp, o.compact.min_count), pcd = PcdBytes(m.tiles, tmp, o.compact.min_count);
  fs::remove_all(tmp);
  const double dc = static_cast<double>(cells);
  nlohmann::json layers = nlohmann::json::array();
  for (size_t li = 0; li < layer_cells.size(); ++li) {
    layers.push_back({{"resolution", layer_res[li]},
                      {"cells", layer_cells[li]},
                      {"bytes_per_cell", layer_cells[li] ? double(layer_bytes[li]) / double(layer_cells[li]) : 0.0}});
  }
  return {{"name", m.name},
          {"layers", layers},
          {"tiles", m.tiles.size()},
          {"cells", cells},
          {"cells_all", cells_all},
          {"source_points", m.source_points},
          {"bytes_per_cell", compact_bytes / dc},
          {"bytes_per_point", static_cast<double>(compact_bytes) / static_cast<double>(m.source_points)},
          {"exact_bytes_per_cell", exact_bytes / static_cast<double>(cells_all)},
          {"vdb_bytes_per_cell", vdb / dc},
          {"pcd_bytes_per_cell", pcd / dc},
          {"raw_bytes_per_cell", 40.0},
          {"encode_cells_per_s", dc / (Median(enc_ms) / 1000.0)},
          {"decode_cells_per_s", dc / (Median(dec_ms) / 1000.0)},
          {"mean_pos_err_m", n ? pos_err / n : 0.0},
          {"cov_rel_err", n ? cov_err / n : 0.0},
          // No scans with the map (a map directory): no registration comparison.
          {"reg_diff_m", m.scans.empty() ? nlohmann::json() : nlohmann::json(reg_m)},
          {"reg_diff_deg", m.scans.empty() ? nlohmann::json() : nlohmann::json(reg_deg)}};
}

int RunCodec(const CodecOptions& o) {
  nlohmann::json maps = nlohmann::json::array();
  auto k07 = Kitti07Map(o.data);
  if (k07.ok()) {
    maps.push_back(Measure(*k07, o));
  } else {
    std::fprintf(stderr, "hdmap-bench codec: skipping the real map: %s\n", k07.status().ToString().c_str());
  }
  if (o.sim_length_m > 0) {
    const fs::path work = fs::temp_directory_path() / ("hdmap-codec-sim-" + std::to_string(::getpid()));
    fs::create_directories(work);
    auto sim = SimMap(o, work);
    fs::remove_all(work);
    if (!sim.ok()) {
      std::fprintf(stderr, "hdmap-bench codec: %s\n", sim.status().ToString().c_str());
      return 1;
    }
    maps.push_back(Measure(*sim, o));
  }
  for (const auto& dir : o.map_dirs) {
    auto md = MapDirMap(dir, fs::path(dir).filename().string());
    if (!md.ok()) {
      std::fprintf(stderr, "hdmap-bench codec: %s\n", md.status().ToString().c_str());
      return 1;
    }
    maps.push_back(Measure(*md, o));
  }
  if (o.json) {
    std::cout << nlohmann::json{{"maps", maps}}.dump() << std::endl;
    return 0;
  }
  std::printf("%-20s %6s %8s %8s %8s %8s %8s %8s %10s %10s %9s %8s %8s %8s\n", "map", "tiles", "cells", "B/cell",
              "B/point", "exactB", "vdbB", "pcdB", "enc c/s", "dec c/s", "pos_mm", "cov_%", "reg_mm", "reg_deg");
  for (const auto& m : maps) {
    std::printf("%-20s %6d %8d %8.2f %8.3f %8.1f %8.2f %8.2f %10.3g %10.3g %9.3f %8.3f %8.3f %8.4f\n",
                m["name"].get<std::string>().c_str(), m["tiles"].get<int>(), m["cells"].get<int>(),
                m["bytes_per_cell"].get<double>(), m["bytes_per_point"].get<double>(),
                m["exact_bytes_per_cell"].get<double>(), m["vdb_bytes_per_cell"].get<double>(),
                m["pcd_bytes_per_cell"].get<double>(), m["encode_cells_per_s"].get<double>(),
                m["decode_cells_per_s"].get<double>(), 1000 * m["mean_pos_err_m"].get<double>(),
                100 * m["cov_rel_err"].get<double>(),
                m["reg_diff_m"].is_null() ? NAN : 1000 * m["reg_diff_m"].get<double>(),
                m["reg_diff_deg"].is_null() ? NAN : m["reg_diff_deg"].get<double>());
  }
  for (const auto& m : maps) {
    std::printf("%-20s compact blocks per layer (keys + cells, without tile headers):",
                m["name"].get<std::string>().c_str());
    for (const auto& l : m["layers"]) {
      std::printf("  %g m: %.2f B/cell", l["resolution"].get<double>(), l["bytes_per_cell"].get<double>());
    }
    std::printf("\n");
  }
  return 0;
}

}  // namespace

void AddCodecBench(CLI::App& app) {
  auto o = std::make_shared<CodecOptions>();
  auto* cmd = app.add_subcommand("codec", "tile codec size/speed/accuracy vs raw, .vdb, PCD and exact");
  cmd->add_option("--data", o->data, "the real-data folder (../shared/data/real)")->capture_default_str();
  cmd->add_flag("--json", o->json, "print one JSON object");
  cmd->add_option("--runs", o->runs, "timed runs (median)")->capture_default_str();
  cmd->add_option("--sim-length", o->sim_length_m, "route length of the simulated map (m; 0: none)")
      ->capture_default_str();
  cmd->add_option("--sim-seed", o->sim_seed, "seed of the simulated map")->capture_default_str();
  cmd->add_option("--map-dir", o->map_dirs, "also measure these map directories (hdmapctl map build)");
  cmd->add_option("--position-step", o->compact.position_step_m)->capture_default_str();
  cmd->add_option("--eigen-bits", o->compact.log_eigen_bits)->capture_default_str();
  cmd->add_option("--eigen-minor-bits", o->compact.log_eigen_minor_bits)->capture_default_str();
  cmd->add_option("--min-count", o->compact.min_count)->capture_default_str();
  cmd->add_option("--rotation-bits", o->compact.rotation_bits)->capture_default_str();
  cmd->add_option("--draco-speed", o->compact.draco_speed)->capture_default_str();
  cmd->add_option("--coarse-cov-step", o->compact.coarse_cov_step)->capture_default_str();
  cmd->add_flag("!--no-predict", o->compact.predict_coarse_layers, "send every layer on its own (as format v1)");
  cmd->callback([o] { g_exit_code = RunCodec(*o); });
}

}  // namespace hdmap::bench
