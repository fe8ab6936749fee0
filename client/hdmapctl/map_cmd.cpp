// hdmapctl map build | export | info: build a map directory from a drive log, export one as an
// Autoware tiled PCD map, describe one. The work is in tools/import (hdmap_import); usage in docs/cli.md.
#include <cmath>
#include <iostream>
#include <memory>

#include "cli_common.hpp"
#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/tools/import/autoware.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"
#include "map_push_cmd.hpp"

namespace hdmap::cli {
namespace {

struct BuildFlags {
  tools::MapBuildConfig c;
  std::string log, out, pose_source = "auto", projector, poses_out;
  std::vector<double> resolutions = {2.0, 1.0};
  bool no_deskew = false, no_sync = false, no_evidence = false, evidence_all_misses = false;
};

struct ExportFlags {
  tools::AutowareExportOptions o;
  std::string map, out, points = "sigma";
  double layer_resolution = 0.0;
  bool no_sync = false;
};

int AlreadyExistsOrFail(const Status& s) {
  if (s.code() == StatusCode::kAlreadyExists) return UsageError(s.message() + ": pass --overwrite to replace it");
  return Fail(s);
}

int RunBuild(BuildFlags& f, const GlobalOptions& g) {
  auto src = tools::ParsePoseSource(f.pose_source);
  if (!src.ok()) return UsageError("--pose-source must be auto, log or gnss");
  f.c.pose_source = *src;
  f.c.tiles.ndt_resolutions = f.resolutions;
  f.c.deskew = !f.no_deskew;
  f.c.evidence = !f.no_evidence;
  f.c.evidence_misses_near_points = !f.evidence_all_misses;
  f.c.sync = !f.no_sync;
  if (!f.projector.empty()) {
    auto p = tools::ReadProjectorInfoFile(f.projector);
    if (!p.ok()) return Fail(p.status());
    f.c.projector = *p;
  }
  auto r = tools::BuildMapFromLog(f.log, f.out, f.c);
  if (!r.ok()) return AlreadyExistsOrFail(r.status());
  const tools::MapBuildSummary& s = *r;
  if (!f.poses_out.empty()) {
    if (Status st = tools::WriteTumPoses(f.poses_out, tools::UsedPoses(s)); !st.ok()) return Fail(st);
  }
  if (g.json) {
    PrintJson({{"map_dir", s.map_dir},
               {"map_id", s.map_id},
               {"job_id", s.job_id},
               {"frame", s.frame},
               {"pose_source", tools::PoseSourceName(s.pose_source)},
               {"projector", tools::ProjectorInfoToYaml(s.projector)},
               {"frames_read", s.frames_read},
               {"frames_used", s.frames_used},
               {"frames_skipped", s.frames_skipped},
               {"frames_deskewed", s.frames_deskewed},
               {"points_read", s.points_read},
               {"points_inserted", s.points_inserted},
               {"refine",
                {{"attempted", s.refine_attempted},
                 {"accepted", s.refine_accepted},
                 {"rejected", s.refine_rejected},
                 {"reanchored", s.refine_reanchored},
                 {"target_builds", s.refine_target_builds}}},
               {"max_prior_deviation_m", s.max_prior_deviation_m},
               {"tiles", s.tiles},
               {"resolutions", f.c.tiles.ndt_resolutions},
               {"cells_per_layer", s.cells_per_layer},
               {"tile_bytes", s.tile_bytes},
               {"peak_resident_tiles", s.peak_resident_tiles},
               {"tile_spills", s.tile_spills},
               {"tile_reloads", s.tile_reloads},
               {"evidence",
                {{"enabled", f.c.evidence},
                 {"cells", s.evidence_cells},
                 {"hits", s.evidence_hits},
                 {"misses", s.evidence_misses},
                 {"rays", s.evidence_rays},
                 {"time_ms", s.evidence_seconds * 1e3}}},
               {"time_ms", s.seconds * 1e3}});
  } else {
    std::cout << "built " << s.map_dir << " (map " << s.map_id << ", " << tools::PoseSourceName(s.pose_source)
              << " poses, frame " << s.frame << "): " << s.frames_used << " of " << s.frames_read << " frames, "
              << s.points_inserted << " points, " << s.tiles << " tiles (" << s.tile_bytes << " bytes)\n";
    std::cout << "cells per layer:";
    for (size_t i = 0; i < s.cells_per_layer.size(); ++i) {
      std::cout << " " << f.c.tiles.ndt_resolutions[i] << " m: " << s.cells_per_layer[i];
    }
    std::cout << "\n";
    if (f.c.evidence) {
      std::cout << "evidence (" << f.c.tiles.evidence_resolution << " m): " << s.evidence_cells << " cells, "
                << s.evidence_hits << " hits, " << s.evidence_misses << " misses from " << s.evidence_rays << " rays; "
                << s.evidence_seconds << " s\n";
    }
    if (s.frames_skipped) std::cout << s.frames_skipped << " frames skipped (no GNSS fix)\n";
    if (f.c.refine) {
      std::cout << "refined " << s.refine_accepted << " of " << s.refine_attempted << " frames (" << s.refine_rejected
                << " rejected by convergence or the gate, " << s.refine_reanchored
                << " GNSS re-anchors); poses moved up to " << s.max_prior_deviation_m << " m from their priors\n";
    }
    std::cout << "peak " << s.peak_resident_tiles << " tiles in memory, " << s.tile_spills << " spills, "
              << s.tile_reloads << " reloads; " << s.seconds << " s\n";
  }
  return kExitOk;
}

int RunExport(ExportFlags& f, const GlobalOptions& g) {
  if (f.points == "sigma")
    f.o.points = tools::AutowareExportPoints::kSigma;
  else if (f.points == "mean")
    f.o.points = tools::AutowareExportPoints::kMean;
  else
    return UsageError("--points must be sigma or mean");
  f.o.sync = !f.no_sync;
  if (f.layer_resolution > 0) {
    auto m = tools::MapDir::Open(f.map);
    if (!m.ok()) return Fail(m.status());
    const auto& res = m->info().tiles.ndt_resolutions;
    f.o.layer = -1;
    for (size_t i = 0; i < res.size(); ++i) {
      if (std::abs(res[i] - f.layer_resolution) < 1e-9) f.o.layer = static_cast<int>(i);
    }
    if (f.o.layer < 0) return UsageError("--layer-resolution: the map has no NDT layer at that resolution");
  }
  auto r = tools::ExportAutowareMap(f.map, f.out, f.o);
  if (!r.ok()) return AlreadyExistsOrFail(r.status());
  const tools::AutowareExportSummary& s = *r;
  if (g.json) {
    PrintJson({{"pcd_dir", s.pcd_dir},
               {"metadata", s.metadata_path},
               {"map_projector_info", s.projector_path},
               {"resolution", s.resolution_m},
               {"files", s.files},
               {"cells", s.cells},
               {"points", s.points},
               {"cells_skipped", s.cells_skipped}});
  } else {
    std::cout << "exported " << s.cells << " cells of the " << s.resolution_m << " m layer as " << s.points
              << " points in " << s.files << " PCD files: " << s.pcd_dir << ", " << s.metadata_path << ", "
              << s.projector_path << "\n";
    if (s.cells_skipped) std::cout << s.cells_skipped << " cells below the minimum count were left out\n";
  }
  return kExitOk;
}

int RunInfo(const std::string& dir, const GlobalOptions& g) {
  auto m = tools::MapDir::Open(dir);
  if (!m.ok()) return Fail(m.status());
  const tools::MapDirInfo& info = m->info();
  std::vector<uint64_t> cells(info.tiles.ndt_resolutions.size(), 0);
  uint64_t bytes = 0, evidence = 0;
  std::map<std::string, uint64_t> provenance;
  double min_x = 0, min_y = 0, max_x = 0, max_y = 0;
  bool first = true;
  for (const auto& e : m->tiles()) {
    auto t = m->LoadTile(e.key);
    if (!t.ok()) return Fail(t.status());
    for (size_t l = 0; l < cells.size(); ++l) cells[l] += t->NumCells(l);
    evidence += t->NumEvidence();
    for (const auto& [job, n] : t->provenance()) provenance[job] += n;
    bytes += e.bytes;
    const double s = info.tiles.tile_size;
    const double x0 = e.key.ix * s, y0 = e.key.iy * s;
    if (first || x0 < min_x) min_x = x0;
    if (first || y0 < min_y) min_y = y0;
    if (first || x0 + s > max_x) max_x = x0 + s;
    if (first || y0 + s > max_y) max_y = y0 + s;
    first = false;
  }
  if (g.json) {
    PrintJson({{"map_id", info.map_id},
               {"frame", info.frame},
               {"source", info.source},
               {"projector", tools::ProjectorInfoToYaml(info.projector)},
               {"tile_size", info.tiles.tile_size},
               {"resolutions", info.tiles.ndt_resolutions},
               {"evidence_resolution", info.tiles.evidence_resolution},
               {"tiles", m->tiles().size()},
               {"tile_bytes", bytes},
               {"cells_per_layer", cells},
               {"evidence_cells", evidence},
               {"bbox", {min_x, min_y, max_x, max_y}},
               {"provenance", provenance}});
  } else {
    std::cout << "map " << info.map_id << " (frame " << info.frame << "), "
              << core::ProjectorTypeName(info.projector.projector_type) << "\n";
    std::cout << "source: " << info.source << "\n";
    std::cout << m->tiles().size() << " tiles of " << info.tiles.tile_size << " m (" << bytes << " bytes), x/y bbox ["
              << min_x << ", " << min_y << "] - [" << max_x << ", " << max_y << "]\n";
    std::cout << "cells per layer:";
    for (size_t i = 0; i < cells.size(); ++i) std::cout << " " << info.tiles.ndt_resolutions[i] << " m: " << cells[i];
    std::cout << "; evidence (" << info.tiles.evidence_resolution << " m): " << evidence << "\n";
    for (const auto& [job, n] : provenance) std::cout << "provenance: " << job << ": " << n << " observations\n";
  }
  return kExitOk;
}

}  // namespace

void AddMapCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto* map =
      app.add_subcommand("map", "map directories (build, export, info, push) and the server's maps (list, get)");
  map->require_subcommand(1);

  auto b = std::make_shared<BuildFlags>();
  tools::MapBuildConfig& c = b->c;
  auto* bc = map->add_subcommand("build", "build a base map (map directory) from a drive log with poses or GNSS/INS");
  bc->add_option("--log", b->log, "input drive log (.hdlog)")->required();
  bc->add_option("--out", b->out, "output map directory")->required();
  bc->add_option("--tile-size", c.tiles.tile_size, "tile edge (m)")->capture_default_str();
  bc->add_option("--resolutions", b->resolutions, "NDT layer resolutions (m), coarse first")->capture_default_str();
  bc->add_option("--evidence-resolution", c.tiles.evidence_resolution, "evidence layer resolution (m)")
      ->capture_default_str();
  bc->add_flag("--refine", c.refine, "NDT-refine each frame against the map built so far (scan-to-map)");
  bc->add_option("--refine-voxel", c.refine_config.source_voxel, "scan downsampling for refinement (m)")
      ->capture_default_str();
  bc->add_option("--pose-source", b->pose_source, "auto, log (T_local_vehicle) or gnss (GNSS + INS)")
      ->capture_default_str();
  bc->add_option("--projector", b->projector,
                 "map_projector_info.yaml: the map frame for GNSS poses (default LocalCartesian at the first fix)");
  bc->add_option("--geoid", c.geoid_pgm, "EGM2008 geoid grid (.pgm) for a projector with vertical_datum EGM2008");
  bc->add_option("--map-id", c.map_id, "map id (default: the log's map id, else its log id)");
  bc->add_option("--job-id", c.job_id, "provenance recorded in the tiles (default: the log id)");
  bc->add_option("--voxel", c.voxel_m, "downsample each frame before insertion (m, 0 = none)")->capture_default_str();
  bc->add_option("--min-range", c.min_range_m, "drop points closer to the sensor (m)")->capture_default_str();
  bc->add_option("--max-range", c.max_range_m, "drop points farther from the sensor (m, 0 = none)")
      ->capture_default_str();
  bc->add_flag("--no-deskew", b->no_deskew, "ignore per-point time offsets");
  bc->add_flag("--no-evidence", b->no_evidence, "leave the evidence layer empty (no ray casting; NDT layers only)");
  bc->add_option("--evidence-max-range", c.evidence_max_range_m, "evidence rays are truncated here (m)")
      ->capture_default_str();
  bc->add_option("--evidence-skip-cells", c.evidence_skip_cells,
                 "cells before a ray's end cell that get no miss (grazing)")
      ->capture_default_str();
  bc->add_option("--evidence-hit-clearance", c.evidence_hit_clearance_cells,
                 "no miss within this many cells of a cell the same frame hit (0-3)")
      ->capture_default_str();
  bc->add_flag("--evidence-all-misses", b->evidence_all_misses,
               "record misses in every crossed cell, not only where the map has points");
  bc->add_option("--max-tiles", c.max_resident_tiles, "tiles kept in memory (the rest is spilled to disk)")
      ->capture_default_str();
  bc->add_option("--frames", c.max_frames, "use at most N frames (-1 = all)")->capture_default_str();
  bc->add_option("--poses-out", b->poses_out, "write the poses used (map frame) as a TUM file");
  bc->add_flag("--overwrite", c.overwrite, "replace an existing map directory");
  bc->add_flag("--no-sync", b->no_sync, "do not fsync (throwaway maps)");
  bc->callback([b, &g, exit_code] { *exit_code = RunBuild(*b, g); });

  auto e = std::make_shared<ExportFlags>();
  auto* ec = map->add_subcommand("export", "export a map directory as an Autoware tiled PCD map");
  ec->add_option("--map", e->map, "map directory")->required();
  ec->add_option("--autoware", e->out, "output Autoware map folder")->required();
  ec->add_option("--layer-resolution", e->layer_resolution, "NDT layer to export (m; default the finest)");
  ec->add_option("--points", e->points, "sigma (8 points per cell, same mean and covariance) or mean (1 per cell)")
      ->capture_default_str();
  ec->add_option("--min-count", e->o.min_count, "leave out cells with fewer points")->capture_default_str();
  ec->add_flag("--overwrite", e->o.overwrite, "replace an existing export");
  ec->add_flag("--no-sync", e->no_sync, "do not fsync");
  ec->callback([e, &g, exit_code] { *exit_code = RunExport(*e, g); });

  auto dir = std::make_shared<std::string>();
  auto* ic = map->add_subcommand("info", "describe a map directory (reads and checks every tile)");
  ic->add_option("--map", *dir, "map directory")->required();
  ic->callback([dir, &g, exit_code] { *exit_code = RunInfo(*dir, g); });

  AddMapPushCommand(map, g, exit_code);
  AddMapServerCommands(map, g, exit_code);
}

}  // namespace hdmap::cli
