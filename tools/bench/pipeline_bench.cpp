// hdmap-bench pipeline: the worker pipeline (workers/) on the fixed simulator scenario suite of
// docs/benchmarks.md ("Pipeline"), scored against the simulator's truth:
//  - per seed: a base drive with true poses → base map (map build: voxel 0.1 m, min range 2 m)
//    → an embedded store (fsync off: a throwaway store); a drive of the changed world with moving
//    actors and GNSS/INS noise (drive seed = seed + 100) → the log store → RunPipeline (timed);
//  - change regions vs the injected changes (tools/sim/evaluate.hpp matching rule), cell IoU of
//    the reported regions' cells vs the truth mask's *decidable* voxels (observed by this drive and
//    known to the mapping drive: DecidableMask), each beside the same figure over every voxel this
//    drive observed; dynamic removal SA/DA/AA
//    (from the log's per-point truth labels, which the pipeline only scores), per-frame
//    registration error vs the true poses — beside the GNSS/INS prior's error (the baseline the
//    registration starts from), realtime factor (drive time / processing time) and per-stage time.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/store_import.hpp"
#include "hdmap/tools/sim/evaluate.hpp"
#include "hdmap/tools/sim/output.hpp"
#include "hdmap/tools/sim/simulator.hpp"
#include "hdmap/workers/pipeline.hpp"
#include "hdmap/workers/pipeline_settings.hpp"
#include "hdmap/workers/truth_scorer.hpp"

namespace hdmap::bench {
namespace {

namespace fs = std::filesystem;
using core::Pose;
using core::Vec3;

struct PipelineOptions {
  std::vector<uint64_t> seeds = {3, 5, 7};
  double length_m = 500;
  int beams = 64;
  int threads = 0;
  std::string dir;
  bool json = false;
  bool keep = false;
  bool diagnostics = false;
  double change_max_range = 0;           ///< > 0: override ChangeConfig::max_range
  int mixed_min_map_hits = -1;           ///< >= 0: override ChangeConfig::mixed_min_map_hits
  double mixed_max_map_miss_ratio = -1;  ///< >= 0: override ChangeConfig::mixed_max_map_miss_ratio
  double grow_ratio_factor = -1;         ///< >= 0: override ChangeConfig::grow_ratio_factor
  std::vector<std::string> sets;         ///< key=value pipeline settings (workers::SetPipelineSetting)
  tools::sim::KeyframeConfig keyframes;  ///< the changed drive as a keyframe log
};

double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(std::floor(pos));
  const double f = pos - static_cast<double>(i);
  return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v.back();
}

struct DriveTruth {
  std::map<uint64_t, Pose> T_world_vehicle;
  std::vector<tools::sim::ChangeRecord> changes;
  tools::sim::ChangeMask mask;
  uint64_t frames = 0;
  double seconds = 0;
  double drive_s = 0;  // the drive's duration (first to last written frame, plus one sweep)
};

Result<DriveTruth> Simulate(const tools::sim::SimConfig& cfg, const std::string& path) {
  DriveTruth truth;
  HDMAP_ASSIGN_OR_RETURN(tools::sim::SimSummary s,
                         tools::sim::SimulateToLog(
                             cfg, path,
                             [&](const hdmap::v1::DriveLogFrame& f, const tools::sim::FrameTruth& t) {
                               truth.T_world_vehicle[f.index()] = t.T_world_vehicle;
                               truth.drive_s = t.time_s + 1.0 / cfg.lidar.rate_hz;
                               return Status::Ok();
                             },
                             &truth.changes));
  truth.mask = s.mask;
  truth.frames = s.frames;
  truth.seconds = s.seconds;
  return truth;
}

struct SeedResult {
  uint64_t seed = 0;
  uint64_t frames = 0, accepted = 0;
  size_t injected = 0;
  tools::sim::MatchResult match;        ///< recall over the decidable changes (the headline)
  tools::sim::MatchResult match_drive;  ///< recall over every change the drive observed
  double cell_iou = 0;                  ///< vs the decidable truth cells (the headline)
  double cell_iou_drive = 0;            ///< vs every truth cell the drive observed
  // Cell diagnostics: observed truth cells by kind, detected cells, and those in both.
  size_t truth_added = 0, truth_removed = 0, found_added = 0, found_removed = 0, detected = 0;
  workers::PipelineStats stats;
  uint64_t labelled_static = 0, static_kept = 0, labelled_dynamic = 0, dynamic_removed = 0;  // truth scoring
  double dynamic_sa = -1, dynamic_da = -1;
  std::vector<double> err_m, err_deg, prior_err_m, prior_err_deg;
  double pipeline_s = 0, drive_s = 0;
  double pipeline_cpu_s = 0;  // CPU time of the whole process (all threads) during RunPipeline
};

void PoseError(const Pose& truth, const Pose& est, std::vector<double>* m, std::vector<double>* deg) {
  const Pose e = truth.inverse() * est;
  m->push_back(e.translation().norm());
  deg->push_back(Eigen::AngleAxisd(e.linear()).angle() * 180.0 / M_PI);
}

// --diagnostics: where the dynamic filter errs, by the voxel record of each scored point (the
// wrongly removed static points by how their voxel became dynamic, the kept dynamic points by
// what their voxel recorded) and by height above the vehicle's ground plane. Wraps the scorer.
class DynamicErrorBreakdown : public workers::FrameObserver {
 public:
  using WhatIsThere = std::function<std::string(const Vec3&)>;  // the world object at a point
  DynamicErrorBreakdown(workers::FrameObserver* inner, WhatIsThere what) : inner_(inner), what_(std::move(what)) {}
  Status OnFrame(const workers::ObservedFrame& f) override {
    HDMAP_RETURN_IF_ERROR(inner_->OnFrame(f));
    if (f.labels.empty()) return Status::Ok();
    std::map<std::string, uint64_t> local;
    for (size_t i = 0; i < f.labels.size() && i < f.points.size(); ++i) {
      if (f.labels[i] != 1 && f.labels[i] != 2) continue;
      const Vec3 p = f.pose * f.points[i];
      const bool dyn = f.dynamic.IsDynamic(p);
      const bool is_static = f.labels[i] == 1;
      if (is_static != dyn) continue;  // scored right
      const core::DynamicVoxel* v = f.dynamic.Find(p);
      const double z = f.points[i].z();
      const char* h = z < 0.25 ? "z<0.25" : z < 1.0 ? "z<1" : z < 2.5 ? "z<2.5" : "z>=2.5";
      const double r = f.points[i].norm();
      const char* rr = r < 10 ? "r<10" : r < 20 ? "r<20" : r < 40 ? "r<40" : "r>=40";
      const std::string prefix = is_static ? "static removed: " : "dynamic kept:   ";
      const std::string cat = !v               ? "no voxel"
                              : v->point_level ? "mixed"
                              : v->grown       ? "grown"
                              : v->dynamic     ? "seed"
                                               : "static";
      std::string k = cat;
      if (v) {
        const uint32_t seen = v->hits + v->misses;
        const double share = seen ? double(v->misses) / seen : 0.0;
        const char* ms = share < 0.5 ? "miss<0.5" : share < 0.7 ? "miss<0.7" : share < 0.9 ? "miss<0.9" : "miss>=0.9";
        k += " " + (v->point_level
                        ? std::string("co ") + std::to_string(std::min<uint32_t>(v->co_misses, 9))
                        : std::string(ms) + " hits " + std::to_string(std::min<uint32_t>(v->hits, 9)) +
                              (v->dynamic ? "" : " co " + std::to_string(std::min<uint32_t>(v->co_misses, 9))));
      }
      ++local[prefix + k];
      ++local[prefix + "by height " + h];
      ++local[prefix + "by range " + rr];
      if (is_static && v && what_) ++local[prefix + "in " + what_(p) + " " + cat];
    }
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [k, n] : local) counts_[k] += n;
    return Status::Ok();
  }
  std::string SummaryJson() const override { return inner_->SummaryJson(); }
  void Print(uint64_t seed) const {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [k, n] : counts_)
      std::fprintf(stderr, "seed %llu: %s: %llu\n", static_cast<unsigned long long>(seed), k.c_str(),
                   static_cast<unsigned long long>(n));
  }

 private:
  workers::FrameObserver* inner_;
  WhatIsThere what_;
  mutable std::mutex mu_;
  std::map<std::string, uint64_t> counts_;
};

Result<SeedResult> RunSeed(const PipelineOptions& o, uint64_t seed, const std::string& dir) {
  SeedResult r;
  r.seed = seed;
  tools::sim::SimConfig base;
  base.seed = seed;
  base.route.length_m = o.length_m;
  base.lidar.beams = o.beams;
  base.threads = o.threads;
  base.log_true_poses = true;
  base.observe_changes_from_base = true;  // what the map will know of each truth voxel
  HDMAP_ASSIGN_OR_RETURN(DriveTruth base_truth, Simulate(base, dir + "/base.hdlog"));
  base.observe_changes_from_base = false;
  core::ProjectorInfo proj;
  proj.projector_type = core::ProjectorType::kLocalCartesian;
  proj.map_origin = {base.origin.latitude_deg, base.origin.longitude_deg, base.origin.height_m};
  tools::MapBuildConfig mb;
  mb.map_id = "bench";
  mb.pose_source = tools::PoseSource::kLog;
  mb.projector = proj;
  mb.min_range_m = 2.0;
  mb.voxel_m = 0.1;
  mb.sync = false;
  HDMAP_RETURN_IF_ERROR(tools::BuildMapFromLog(dir + "/base.hdlog", dir + "/basemap", mb).status());
  storage::EmbeddedStoreConfig sc;
  sc.root = dir + "/store";
  sc.fsync = false;
  HDMAP_ASSIGN_OR_RETURN(storage::Stores stores, storage::OpenEmbeddedStore(sc));
  tools::StoreImportOptions io;
  io.map_id = "bench";
  HDMAP_RETURN_IF_ERROR(tools::ImportMapDirIntoStore(dir + "/basemap", stores, io).status());

  tools::sim::SimConfig drive = base;
  drive.log_true_poses = false;
  drive.scenario = {.changed = true, .dynamic = true};
  drive.drive_seed = seed + 100;
  drive.map_id = "bench";
  drive.keyframes = o.keyframes;  // the uploaded drive only; the map comes from the full-rate base drive
  HDMAP_ASSIGN_OR_RETURN(DriveTruth truth, Simulate(drive, dir + "/drive.hdlog"));
  r.injected = truth.changes.size();
  r.frames = truth.frames;
  r.drive_s = truth.drive_s;
  HDMAP_RETURN_IF_ERROR(
      tools::PutLogIntoStore(stores, dir + "/drive.hdlog", "drive", drive.vehicle_id, "bench").status());

  HDMAP_ASSIGN_OR_RETURN(core::MapProjector projector, core::MapProjector::Create(proj));
  HDMAP_ASSIGN_OR_RETURN(storage::MapInfo map, stores.tiles->GetMap("bench"));
  workers::TruthLabelScorer scorer;
  workers::PipelineInput in{stores, map, projector, "bench-job", "drive"};
  std::unique_ptr<tools::sim::Simulator> world_for_diagnostics;
  DynamicErrorBreakdown::WhatIsThere what;
  if (o.diagnostics) {
    HDMAP_ASSIGN_OR_RETURN(world_for_diagnostics, tools::sim::Simulator::Create(drive));
    what = [w = world_for_diagnostics.get()](const Vec3& p) -> std::string {
      for (const auto& obj : w->world().objects())
        for (const auto& prim : obj.primitives) {
          const tools::sim::Aabb b = tools::sim::Bounds(prim);
          if (((b.min.array() - 0.1) <= p.array()).all() && (p.array() <= (b.max.array() + 0.1)).all())
            return std::string(tools::sim::ObjectKindName(obj.kind));
        }
      return "terrain";
    };
  }
  DynamicErrorBreakdown breakdown(&scorer, what);
  in.observer = o.diagnostics ? static_cast<workers::FrameObserver*>(&breakdown) : &scorer;
  workers::PipelineConfig cfg;
  cfg.num_threads = o.threads;
  if (o.change_max_range > 0) cfg.change.max_range_m = o.change_max_range;
  if (o.mixed_min_map_hits >= 0) cfg.change.mixed_min_map_hits = static_cast<uint32_t>(o.mixed_min_map_hits);
  if (o.mixed_max_map_miss_ratio >= 0) cfg.change.mixed_max_map_miss_ratio = o.mixed_max_map_miss_ratio;
  if (o.grow_ratio_factor >= 0) cfg.change.grow_ratio_factor = o.grow_ratio_factor;
  for (const auto& kv : o.sets) HDMAP_RETURN_IF_ERROR(workers::SetPipelineSetting(kv, &cfg).WithContext("--set"));
  const auto t0 = std::chrono::steady_clock::now();
  const std::clock_t c0 = std::clock();  // process CPU time: nothing else runs during the pipeline
  HDMAP_ASSIGN_OR_RETURN(workers::PipelineOutput out, workers::RunPipeline(in, cfg));
  r.pipeline_cpu_s = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  r.pipeline_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.stats = out.result.stats;
  r.accepted = r.stats.frames_accepted;
  r.labelled_static = scorer.labelled_static(), r.static_kept = scorer.static_kept();
  r.labelled_dynamic = scorer.labelled_dynamic(), r.dynamic_removed = scorer.dynamic_removed();
  r.dynamic_sa = scorer.sa(), r.dynamic_da = scorer.da();
  if (o.diagnostics) breakdown.Print(seed);

  // Registration vs truth, and the GNSS/INS prior (the baseline) vs truth.
  for (const auto& q : out.result.frames) {
    if (!q.accepted) continue;
    PoseError(truth.T_world_vehicle.at(q.index), q.alignment->transform, &r.err_m, &r.err_deg);
  }
  {
    HDMAP_ASSIGN_OR_RETURN(auto reader, storage::LogReader::Open(dir + "/drive.hdlog"));
    HDMAP_ASSIGN_OR_RETURN(hdmap::v1::DriveLogHeader h, reader->ReadHeader());
    const storage::SensorRig rig = storage::SensorRig::FromHeader(h);
    hdmap::v1::DriveLogFrame f;
    while (true) {
      HDMAP_ASSIGN_OR_RETURN(bool have, reader->Next(&f));
      if (!have) break;
      auto p = storage::GnssInsPose(f, projector, rig);
      if (p.ok()) PoseError(truth.T_world_vehicle.at(f.index()), *p, &r.prior_err_m, &r.prior_err_deg);
    }
  }
  // Regions and cells vs truth.
  std::vector<tools::sim::DetectedBox> boxes;
  for (const auto& reg : out.regions) boxes.push_back({reg.bbox_min, reg.bbox_max});
  // Decidable truth: voxels both the mapping drive and this drive knew (tools/sim/evaluate.hpp).
  HDMAP_ASSIGN_OR_RETURN(const tools::sim::ChangeMask decidable,
                         tools::sim::DecidableMask(truth.mask, base_truth.mask));
  r.match = tools::sim::MatchRegions(tools::sim::TruthFromRecords(truth.changes, decidable), boxes);
  r.match_drive = tools::sim::MatchRegions(tools::sim::TruthFromRecords(truth.changes, truth.mask), boxes);
  auto less = [](const Eigen::Vector3i& a, const Eigen::Vector3i& b) {
    return std::lexicographical_compare(a.data(), a.data() + 3, b.data(), b.data() + 3);
  };
  std::set<Eigen::Vector3i, decltype(less)> truth_cells(less), drive_cells(less), world_cells(less), detected(less);
  for (const auto& c : out.changed_cells) detected.insert(c);
  for (const auto& v : truth.mask.voxels) {
    world_cells.insert(Eigen::Vector3i(v.ix, v.iy, v.iz));
    if (v.observations > 0) drive_cells.insert(Eigen::Vector3i(v.ix, v.iy, v.iz));
  }
  for (const auto& v : decidable.voxels) {
    if (v.observations == 0) continue;
    const Eigen::Vector3i k(v.ix, v.iy, v.iz);
    truth_cells.insert(k);
    const bool added = v.change == tools::sim::VoxelChange::kAdded;
    (added ? r.truth_added : r.truth_removed) += 1;
    if (detected.count(k)) (added ? r.found_added : r.found_removed) += 1;
  }
  r.detected = detected.size();
  if (o.diagnostics) {
    // Why each observed truth cell the report missed was missed, by what the detector recorded
    // there (out.mask), and how far it lies from the nearest reported cell.
    const double min_looks = workers::PipelineConfig{}.change.min_support_looks;
    std::map<std::string, size_t> why;
    for (const auto& v : decidable.voxels) {
      if (v.observations == 0) continue;
      const Eigen::Vector3i k(v.ix, v.iy, v.iz);
      if (detected.count(k)) continue;
      const bool added = v.change == tools::sim::VoxelChange::kAdded;
      const core::ChangeCell* c = out.mask.Find(k);
      int near = 1 << 20;
      for (const auto& d : detected) near = std::min(near, (d - k).cwiseAbs().maxCoeff());
      std::string key = added ? "added:   " : "removed: ";
      if (!c) {
        key +=
            added
                ? "no point of the log within the detector's range"
                : "untracked: no frame hit or crossed it (no crossable map surface there, or rays only from beyond the "
                  "detector's range)";
      } else if (!added) {
        key += !c->map_surface                ? "no map surface there (the map never had it)"
               : c->crossed_looks < min_looks ? "map surface crossed in < min_support_looks looks"
                                              : "map surface crossed, below the ratio or seen through before";
      } else {
        key += c->unexplained_frames == 0         ? "hits explained by the map or new visibility only"
               : c->unexplained_looks < min_looks ? "unexplained in < min_support_looks looks"
                                                  : "unexplained, below the ratio";
      }
      key += near <= 2 ? " [<= 1 m from a region]" : " [farther]";
      ++why[key];
    }
    // Regions at no true change, with the nearest truth box.
    const tools::sim::Simulator* world = world_for_diagnostics.get();  // made before the pipeline ran
    const auto truths = tools::sim::TruthFromRecords(truth.changes, decidable);
    for (size_t i = 0; i < out.regions.size(); ++i) {
      const storage::ChangeRegion& g = out.regions[i];
      const Vec3 c = 0.5 * (g.bbox_min + g.bbox_max), e = g.bbox_max - g.bbox_min;
      if (r.match.region_truth[i] >= 0) {
        std::fprintf(stderr,
                     "seed %llu: region at true change #%d: type %d at (%.1f, %.1f, %.1f) size %.1f x %.1f x %.1f, "
                     "%.2f m3, confidence %.2f, %u frames\n",
                     static_cast<unsigned long long>(seed), r.match.region_truth[i], static_cast<int>(g.type), c.x(),
                     c.y(), c.z(), e.x(), e.y(), e.z(), g.volume_m3, g.confidence, g.supporting_frames);
        continue;
      }
      double best = 1e9;
      std::string near;
      for (const auto& t : truths) {
        for (const auto& b : t.boxes) {
          const Vec3 d = (b.min - c).cwiseMax(c - b.max).cwiseMax(0.0);
          if (d.norm() < best) best = d.norm(), near = t.type + " #" + std::to_string(t.id);
        }
      }
      // What the base world has there: the objects whose primitive boxes come within 0.5 m.
      std::string objects;
      for (const auto& obj : world->base_world().objects()) {
        for (const auto& prim : obj.primitives) {
          const tools::sim::Aabb b = tools::sim::Bounds(prim);
          const Vec3 d = (b.min - g.bbox_max).cwiseMax(g.bbox_min - b.max).cwiseMax(0.0);
          if (d.norm() > 0.5) continue;
          objects += " " + std::string(tools::sim::ObjectKindName(obj.kind)) + "#" + std::to_string(obj.id);
          break;
        }
      }
      std::fprintf(stderr,
                   "seed %llu: region at no true change: type %d at (%.1f, %.1f, %.1f) size %.1f x %.1f x %.1f, "
                   "%.2f m3, confidence %.2f, %u frames; nearest truth %s at %.1f m; base-world objects:%s\n",
                   static_cast<unsigned long long>(seed), static_cast<int>(g.type), c.x(), c.y(), c.z(), e.x(), e.y(),
                   e.z(), g.volume_m3, g.confidence, g.supporting_frames, near.c_str(), best,
                   objects.empty() ? " none (terrain)" : objects.c_str());
    }
    // Observable truths no region matched, with the nearest region.
    for (size_t ti = 0; ti < truths.size(); ++ti) {
      const tools::sim::TruthChange& t = truths[ti];
      if (t.observed_voxels == 0 || r.match.truth_matched[ti]) continue;
      for (const auto& b : t.boxes) {
        const Vec3 c = 0.5 * (b.min + b.max), e = b.max - b.min;
        double best = 1e9;
        for (const auto& g : out.regions) {
          const Vec3 d = (g.bbox_min - c).cwiseMax(c - g.bbox_max).cwiseMax(0.0);
          best = std::min(best, d.norm());
        }
        std::map<std::string, size_t> reasons;
        for (const auto& v : decidable.voxels) {
          if (v.change_id != t.id || v.observations == 0) continue;
          const core::ChangeCell* cell = out.mask.Find(Eigen::Vector3i(v.ix, v.iy, v.iz));
          std::string k = v.change == tools::sim::VoxelChange::kAdded ? "added " : "removed ";
          if (!cell) {
            k += "untracked";
          } else {
            k += (cell->map_surface ? "surf" : "nosurf") + std::string(" hit ") + std::to_string(cell->hit_frames) +
                 " crossed " + std::to_string(cell->crossed_frames) + " type " +
                 std::to_string(static_cast<int>(cell->type));
          }
          ++reasons[k];
        }
        for (const auto& [k, n] : reasons) std::fprintf(stderr, "    %3zu  %s\n", n, k.c_str());
        std::fprintf(
            stderr,
            "seed %llu: truth not found: %s #%u box at (%.1f, %.1f, %.1f) size %.1f x %.1f x %.1f, %u observed "
            "voxels; nearest region %.1f m\n",
            static_cast<unsigned long long>(seed), t.type.c_str(), t.id, c.x(), c.y(), c.z(), e.x(), e.y(), e.z(),
            t.observed_voxels, best);
      }
    }
    // Per true change: its decidable cells, how many the report found, and how many the detector
    // never tracked (where the cell IoU is lost).
    for (const auto& rec : truth.changes) {
      size_t n[2] = {}, found[2] = {}, untracked[2] = {};
      for (const auto& v : decidable.voxels) {
        if (v.change_id != rec.id || v.observations == 0) continue;
        const int a = v.change == tools::sim::VoxelChange::kAdded ? 0 : 1;
        const Eigen::Vector3i k(v.ix, v.iy, v.iz);
        ++n[a];
        if (detected.count(k)) {
          ++found[a];
        } else if (!out.mask.Find(k)) {
          ++untracked[a];
        }
      }
      std::fprintf(stderr,
                   "seed %llu: change #%u %s %s (%.1f m3, %.1f m from the route): added %zu/%zu found (%zu untracked), "
                   "removed %zu/%zu found (%zu untracked)\n",
                   static_cast<unsigned long long>(seed), rec.id,
                   std::string(tools::sim::ChangeTypeName(rec.type)).c_str(),
                   std::string(tools::sim::ObjectKindName(rec.kind)).c_str(), rec.volume_m3, rec.d, found[0], n[0],
                   untracked[0], found[1], n[1], untracked[1]);
    }
    // Reported cells at no decidable truth (what the union loses), by the detector's type for the
    // cell and the distance to the nearest truth cell of any change (decidable or not).
    {
      std::map<std::string, size_t> fp;
      for (const auto& k : detected) {
        if (truth_cells.count(k) || world_cells.count(k)) continue;
        int near = 1 << 20;
        for (const auto& w : world_cells) near = std::min(near, (w - k).cwiseAbs().maxCoeff());
        const core::ChangeCell* c = out.mask.Find(k);
        std::string key = c ? core::ChangeTypeName(c->type) : "unobserved";
        key += c && c->map_surface ? " (map surface)" : " (no map surface)";
        key += near <= 1 ? " [next to a truth cell]" : near <= 4 ? " [<= 2 m from a truth cell]" : " [farther]";
        ++fp[key];
      }
      std::fprintf(stderr, "seed %llu: reported cells at no truth:\n", static_cast<unsigned long long>(seed));
      for (const auto& [k, n] : fp) std::fprintf(stderr, "  %6zu  %s\n", n, k.c_str());
    }
    std::fprintf(stderr, "seed %llu: truth cells missed by the report:\n", static_cast<unsigned long long>(seed));
    for (const auto& [k, n] : why) std::fprintf(stderr, "  %6zu  %s\n", n, k.c_str());
  }
  // Cell IoU against the decidable truth cells. A reported cell that is a true change of the
  // world the map could not decide (its mapping drive never saw it) is neither right nor wrong:
  // it counts in neither the intersection nor the union.
  size_t inter = 0, neutral = 0;
  for (const auto& c : detected) {
    if (truth_cells.count(c)) {
      ++inter;
    } else if (world_cells.count(c)) {
      ++neutral;
    }
  }
  const size_t uni = truth_cells.size() + detected.size() - inter - neutral;
  r.cell_iou = uni > 0 ? static_cast<double>(inter) / static_cast<double>(uni) : 1.0;
  // And against every truth cell this drive observed (the world's truth).
  size_t inter_d = 0;
  for (const auto& c : detected) inter_d += drive_cells.count(c);
  const size_t uni_d = drive_cells.size() + detected.size() - inter_d;
  r.cell_iou_drive = uni_d > 0 ? static_cast<double>(inter_d) / static_cast<double>(uni_d) : 1.0;
  return r;
}

int RunPipelineBench(const PipelineOptions& o) {
  const std::string root = (fs::path(o.dir.empty() ? fs::temp_directory_path().string() : o.dir) /
                            ("hdmap-bench-pipeline-" + std::to_string(::getpid())))
                               .string();
  std::vector<SeedResult> results;
  for (uint64_t seed : o.seeds) {
    const std::string dir = root + "/seed" + std::to_string(seed);
    fs::create_directories(dir);
    auto r = RunSeed(o, seed, dir);
    if (!o.keep) fs::remove_all(dir);
    if (!r.ok()) {
      std::cerr << "hdmap-bench pipeline: seed " << seed << ": " << r.status().ToString() << "\n";
      return 1;
    }
    if (!o.json) {
      std::printf(
          "seed %llu: %llu/%llu frames registered; regions %zu (%zu at a true change), changes %zu "
          "(%zu decidable, %zu found; %zu observed, %zu found); precision %.3f recall %.3f (%.3f over observed) "
          "cell IoU %.3f (%.3f vs every observed cell); SA %.4f DA %.4f; "
          "err p50 %.3f m %.3f deg (GNSS prior %.2f m %.2f deg); %.1f s for %.1f s of drive; cells: "
          "added %zu/%zu removed %zu/%zu found, %zu detected\n",
          static_cast<unsigned long long>(seed), static_cast<unsigned long long>(r->accepted),
          static_cast<unsigned long long>(r->frames), r->match.regions, r->match.matched_regions, r->match.truths,
          r->match.observable_truths, r->match.matched_observable_truths, r->match_drive.observable_truths,
          r->match_drive.matched_observable_truths, r->match.precision, r->match.recall, r->match_drive.recall,
          r->cell_iou, r->cell_iou_drive, r->dynamic_sa, r->dynamic_da, Percentile(r->err_m, 0.5),
          Percentile(r->err_deg, 0.5), Percentile(r->prior_err_m, 0.5), Percentile(r->prior_err_deg, 0.5),
          r->pipeline_s, r->drive_s, r->found_added, r->truth_added, r->found_removed, r->truth_removed, r->detected);
      std::fflush(stdout);
    }
    results.push_back(std::move(*r));
  }
  if (o.keep) {
    std::fprintf(stderr, "hdmap-bench pipeline: kept %s\n", root.c_str());
  } else {
    fs::remove_all(root);
  }
  // Pooled over the suite: regions and truths summed, points summed, frame errors pooled.
  size_t regions = 0, matched_regions = 0, observable = 0, found = 0, injected = 0, observed = 0, found_observed = 0;
  uint64_t st = 0, sk = 0, dy = 0, dr = 0, frames = 0;
  double pipeline_s = 0, pipeline_cpu_s = 0, drive_s = 0, ms_reg = 0, ms_dyn = 0, ms_chg = 0, ms_upd = 0, iou_sum = 0,
         iou_drive_sum = 0;
  std::vector<double> em, ed, pm, pd;
  for (const auto& r : results) {
    regions += r.match.regions, matched_regions += r.match.matched_regions;
    observable += r.match.observable_truths, found += r.match.matched_observable_truths;
    observed += r.match_drive.observable_truths, found_observed += r.match_drive.matched_observable_truths;
    iou_drive_sum += r.cell_iou_drive;
    injected += r.injected;
    st += r.labelled_static, sk += r.static_kept, dy += r.labelled_dynamic, dr += r.dynamic_removed;
    frames += r.frames;
    pipeline_s += r.pipeline_s, drive_s += r.drive_s, pipeline_cpu_s += r.pipeline_cpu_s;
    ms_reg += r.stats.ms_register, ms_dyn += r.stats.ms_dynamic, ms_chg += r.stats.ms_change,
        ms_upd += r.stats.ms_update;
    iou_sum += r.cell_iou;
    em.insert(em.end(), r.err_m.begin(), r.err_m.end());
    ed.insert(ed.end(), r.err_deg.begin(), r.err_deg.end());
    pm.insert(pm.end(), r.prior_err_m.begin(), r.prior_err_m.end());
    pd.insert(pd.end(), r.prior_err_deg.begin(), r.prior_err_deg.end());
  }
  const double precision = regions ? double(matched_regions) / double(regions) : 1.0;
  const double recall = observable ? double(found) / double(observable) : 1.0;
  const double recall_observed = observed ? double(found_observed) / double(observed) : 1.0;
  const double nres = results.empty() ? 1.0 : double(results.size());
  const double sa = st ? double(sk) / double(st) : 0.0, da = dy ? double(dr) / double(dy) : 0.0;
  const double fpf = frames ? 1.0 / double(frames) : 0.0;
  nlohmann::json j = {
      {"seeds", o.seeds},
      {"length_m", o.length_m},
      {"beams", o.beams},
      {"keyframes",
       {{"every_m", o.keyframes.every_m}, {"every_deg", o.keyframes.every_deg}, {"every_s", o.keyframes.every_s}}},
      {"injected_changes", injected},
      {"decidable_changes", observable},
      {"observed_changes", observed},
      {"region_recall", recall},
      {"region_recall_observed", recall_observed},
      {"region_precision", precision},
      {"cell_iou", results.empty() ? 0.0 : iou_sum / nres},
      {"cell_iou_observed", results.empty() ? 0.0 : iou_drive_sum / nres},
      {"dynamic_sa", sa},
      {"dynamic_da", da},
      {"dynamic_aa", std::sqrt(sa * da)},
      {"frames", frames},
      {"frame_err_m_p50", Percentile(em, 0.5)},
      {"frame_err_m_p99", Percentile(em, 0.99)},
      {"frame_err_deg_p50", Percentile(ed, 0.5)},
      {"frame_err_deg_p99", Percentile(ed, 0.99)},
      {"gnss_prior_err_m_p50", Percentile(pm, 0.5)},
      {"gnss_prior_err_m_p99", Percentile(pm, 0.99)},
      {"gnss_prior_err_deg_p50", Percentile(pd, 0.5)},
      {"realtime_factor", pipeline_s > 0 ? drive_s / pipeline_s : 0.0},
      // CPU per frame (all threads) is steadier than wall time on a shared machine: steal and
      // other tenants inflate wall time far more than CPU time.
      {"cpu_ms_per_frame", pipeline_cpu_s * 1e3 * fpf},
      {"stage_ms_per_frame",
       {{"register", ms_reg * fpf}, {"dynamic", ms_dyn * fpf}, {"change", ms_chg * fpf}, {"update", ms_upd * fpf}}}};
  if (o.json) {
    std::cout << j.dump() << "\n";
  } else {
    std::printf(
        "suite: precision %.3f recall %.3f (%.3f over observed) cell IoU %.3f (%.3f vs every observed "
        "cell); SA %.4f DA %.4f AA %.4f; frame error p50/p99 "
        "%.3f/%.3f m, %.3f/%.3f deg (GNSS prior p50 %.2f m); realtime factor %.2f\n",
        precision, recall, recall_observed, j["cell_iou"].get<double>(), j["cell_iou_observed"].get<double>(), sa, da,
        std::sqrt(sa * da), Percentile(em, 0.5), Percentile(em, 0.99), Percentile(ed, 0.5), Percentile(ed, 0.99),
        Percentile(pm, 0.5), j["realtime_factor"].get<double>());
    std::printf("stage ms per frame: register %.1f, dynamic %.1f, change %.1f, update %.1f; CPU %.1f ms per frame\n",
                ms_reg * fpf, ms_dyn * fpf, ms_chg * fpf, ms_upd * fpf, pipeline_cpu_s * 1e3 * fpf);
  }
  return 0;
}

}  // namespace

void AddPipelineOptions(CLI::App* cmd) {
  auto o = std::make_shared<PipelineOptions>();
  cmd->add_option("--seeds", o->seeds, "world seeds (drive seed = seed + 100)")->capture_default_str();
  cmd->add_option("--length-m", o->length_m, "route length per seed (m)")->capture_default_str();
  cmd->add_option("--beams", o->beams, "LiDAR beams")->capture_default_str();
  cmd->add_option("--threads", o->threads, "threads (simulator and pipeline; 0 = all cores)")->capture_default_str();
  cmd->add_option("--dir", o->dir, "directory for the temporary stores (default: the system temp dir)");
  cmd->add_flag("--keep", o->keep, "keep each seed's logs, map and store");
  cmd->add_option("--keyframes-m", o->keyframes.every_m,
                  "the changed drive as keyframes: a frame each time the vehicle moved this far (m; 0: off)");
  cmd->add_option("--keyframes-deg", o->keyframes.every_deg, "... or turned this much (deg; 0: off)");
  cmd->add_option("--keyframes-s", o->keyframes.every_s, "... or this much time passed (s; 0: off)");
  cmd->add_flag("--diagnostics", o->diagnostics,
                "per seed, the regions at no true change and why the truth cells the report missed were "
                "missed (stderr)");
  cmd->add_option("--change-max-range", o->change_max_range,
                  "override the change detector's max_range (m; default: ChangeConfig's)");
  cmd->add_option("--mixed-min-map-hits", o->mixed_min_map_hits,
                  "override ChangeConfig::mixed_min_map_hits (0 = off; default: ChangeConfig's)");
  cmd->add_option("--mixed-max-map-miss-ratio", o->mixed_max_map_miss_ratio,
                  "override ChangeConfig::mixed_max_map_miss_ratio (default: ChangeConfig's)");
  cmd->add_option("--grow-ratio-factor", o->grow_ratio_factor,
                  "override ChangeConfig::grow_ratio_factor (0 = no hysteresis; default: ChangeConfig's)");
  cmd->add_option("--set", o->sets, "KEY=VALUE: any pipeline setting (hdmapd --describe-pipeline), repeatable");
  cmd->add_flag("--json", o->json, "print one JSON object");
  cmd->callback([o] { g_exit_code = RunPipelineBench(*o); });
}

}  // namespace hdmap::bench

// hdmap-bench-pipeline: `hdmap-bench pipeline` runs this executable (see bench_main.cpp: it links
// no PCL, whose VTK dependency brings its own TBB scheduler state that crashed task_arena
// creation after the simulator's arena in the same process).
int main(int argc, char** argv) {
  CLI::App app{"hdmap-bench pipeline: the worker pipeline on the simulator scenario suite, scored against truth"};
  hdmap::bench::AddPipelineOptions(&app);
  CLI11_PARSE(app, argc, argv);
  return hdmap::bench::g_exit_code;
}

namespace hdmap::bench {}  // namespace hdmap::bench
