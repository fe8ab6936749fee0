// hdmapctl pipeline run: the worker pipeline offline, a drive log against a map directory, in a
// throwaway embedded store (nothing is written beside the inputs). Prints the regions, the
// per-frame registration and, with --diagnostics, why each unreported cluster of disagreeing
// cells did not qualify (core::ExplainUnreported).
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <iostream>

#include "cli_common.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/storage/projector_yaml.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/tools/import/store_import.hpp"
#include "hdmap/workers/pipeline.hpp"
#include "hdmap/workers/pipeline_settings.hpp"

namespace hdmap::cli {
namespace {

namespace fs = std::filesystem;

struct PipelineOptions {
  std::string map_dir, log;
  bool diagnostics = false, review = false;
  int threads = 0;
  std::vector<std::string> sets;  // key=value
};

const char* TypeName(storage::ChangeType t) {
  switch (t) {
    case storage::ChangeType::kAdded:
      return "added";
    case storage::ChangeType::kRemoved:
      return "removed";
    default:
      return "changed";
  }
}

Status Run(const PipelineOptions& o, const GlobalOptions& g) {
  workers::PipelineConfig cfg;
  cfg.num_threads = o.threads;
  for (const std::string& kv : o.sets)
    HDMAP_RETURN_IF_ERROR(workers::SetPipelineSetting(kv, &cfg).WithContext("--set"));
  if (!fs::is_regular_file(o.log)) return Status::NotFound("--log: no such file: " + o.log);
  if (!fs::is_directory(o.map_dir)) return Status::NotFound("--map: no such directory: " + o.map_dir);
  // A throwaway store in the system temp dir, removed on every path out.
  std::string tmpl = (fs::temp_directory_path() / "hdmapctl-pipeline-XXXXXX").string();
  if (!::mkdtemp(tmpl.data())) return Status::Internal("cannot create a temporary directory in " + tmpl);
  struct Cleanup {
    std::string dir;
    ~Cleanup() {
      std::error_code ec;
      fs::remove_all(dir, ec);
    }
  } cleanup{tmpl};
  storage::EmbeddedStoreConfig sc;
  sc.root = tmpl + "/store";
  sc.fsync = false;
  HDMAP_ASSIGN_OR_RETURN(storage::Stores stores, storage::OpenEmbeddedStore(sc));
  tools::StoreImportOptions io;
  io.review_policy = o.review ? storage::ReviewPolicy::kReview : storage::ReviewPolicy::kAutoMerge;
  HDMAP_RETURN_IF_ERROR(tools::ImportMapDirIntoStore(o.map_dir, stores, io).status());
  HDMAP_ASSIGN_OR_RETURN(std::vector<storage::MapInfo> maps, stores.tiles->ListMaps());
  if (maps.size() != 1)
    return Status::Internal("the map directory imported as " + std::to_string(maps.size()) + " maps");
  const storage::MapInfo map = maps.front();
  const std::string log_id = fs::path(o.log).stem().string();
  HDMAP_RETURN_IF_ERROR(tools::PutLogIntoStore(stores, o.log, log_id, "offline", map.map_id).status());
  HDMAP_ASSIGN_OR_RETURN(core::ProjectorInfo pinfo, storage::ParseProjectorInfoYaml(map.projector_yaml));
  HDMAP_ASSIGN_OR_RETURN(core::MapProjector projector, core::MapProjector::Create(pinfo));
  workers::PipelineInput in{stores, map, projector, "offline-" + log_id, log_id};
  HDMAP_ASSIGN_OR_RETURN(workers::PipelineOutput out,
                         workers::RunPipeline(in, cfg, [](const storage::JobProgress&) { return Status::Ok(); }));
  std::vector<core::UnreportedCluster> unreported;
  if (o.diagnostics) {
    HDMAP_ASSIGN_OR_RETURN(unreported, core::ExplainUnreported(out.mask, cfg.change, cfg.cluster));
  }

  const auto& st = out.result.stats;
  if (g.json) {
    nlohmann::json j;
    j["map_id"] = map.map_id;
    j["log_id"] = log_id;
    j["stats"] = nlohmann::json::parse(st.ToJson());
    nlohmann::json regions = nlohmann::json::array();
    for (const auto& r : out.regions) {
      regions.push_back({{"type", TypeName(r.type)},
                         {"state", r.state == storage::RegionState::kConfirmed ? "confirmed" : "candidate"},
                         {"bbox_min", {r.bbox_min.x(), r.bbox_min.y(), r.bbox_min.z()}},
                         {"bbox_max", {r.bbox_max.x(), r.bbox_max.y(), r.bbox_max.z()}},
                         {"volume_m3", r.volume_m3},
                         {"confidence", r.confidence},
                         {"supporting_frames", r.supporting_frames},
                         {"lat_deg", r.centroid_lat_deg},
                         {"lon_deg", r.centroid_lon_deg}});
    }
    j["regions"] = regions;
    nlohmann::json frames = nlohmann::json::array();
    for (const auto& f : out.result.frames) {
      nlohmann::json fj{{"index", f.index}, {"timestamp_ns", f.timestamp_ns}, {"accepted", f.accepted}};
      if (!f.reject_reason.empty()) fj["reject_reason"] = f.reject_reason;
      if (f.alignment) {
        const core::Vec3 t = f.alignment->transform.translation();
        fj["position"] = {t.x(), t.y(), t.z()};
        fj["nvtl"] = f.alignment->nvtl;
        fj["iterations"] = f.alignment->iterations;
      }
      frames.push_back(fj);
    }
    j["frames"] = frames;
    if (o.diagnostics) {
      nlohmann::json u = nlohmann::json::array();
      for (const auto& c : unreported) {
        const core::Vec3 m = (c.cluster.bbox_min + c.cluster.bbox_max) / 2;
        u.push_back({{"centre", {m.x(), m.y(), m.z()}},
                     {"cells", c.cluster.num_cells()},
                     {"support_looks", c.cluster.support_looks},
                     {"best_ratio", c.best_ratio},
                     {"reasons", c.reasons}});
      }
      j["unreported"] = u;
    }
    PrintJson(j);
    return Status::Ok();
  }
  std::printf(
      "map %s, log %s: %llu of %llu frames registered, %zu regions; points merged %llu, held %llu, withheld %llu\n",
      map.map_id.c_str(), log_id.c_str(), static_cast<unsigned long long>(st.frames_accepted),
      static_cast<unsigned long long>(st.frames_total), out.regions.size(),
      static_cast<unsigned long long>(st.points_merged), static_cast<unsigned long long>(st.points_held),
      static_cast<unsigned long long>(st.points_withheld));
  for (const auto& r : out.regions) {
    const core::Vec3 c = (r.bbox_min + r.bbox_max) / 2;
    std::printf(
        "  region %-7s %-9s centre (%.2f, %.2f, %.2f) size %.1f x %.1f x %.1f m, %.2f m3, confidence %.2f, %u frames\n",
        TypeName(r.type), r.state == storage::RegionState::kConfirmed ? "confirmed" : "candidate", c.x(), c.y(), c.z(),
        r.bbox_max.x() - r.bbox_min.x(), r.bbox_max.y() - r.bbox_min.y(), r.bbox_max.z() - r.bbox_min.z(), r.volume_m3,
        r.confidence, r.supporting_frames);
  }
  for (const auto& f : out.result.frames) {
    if (f.alignment) {
      const core::Vec3 t = f.alignment->transform.translation();
      std::printf("  frame %llu %s at (%.2f, %.2f, %.2f) nvtl %.2f%s%s\n", static_cast<unsigned long long>(f.index),
                  f.accepted ? "accepted" : "rejected", t.x(), t.y(), t.z(), f.alignment->nvtl,
                  f.reject_reason.empty() ? "" : ": ", f.reject_reason.c_str());
    } else {
      std::printf("  frame %llu rejected: %s\n", static_cast<unsigned long long>(f.index), f.reject_reason.c_str());
    }
  }
  for (const auto& c : unreported) {
    const core::Vec3 m = (c.cluster.bbox_min + c.cluster.bbox_max) / 2;
    std::string why;
    for (const auto& r : c.reasons) why += (why.empty() ? "" : "; ") + r;
    std::printf("  unreported %u cells at (%.2f, %.2f, %.2f): %s\n", c.cluster.num_cells(), m.x(), m.y(), m.z(),
                why.c_str());
  }
  return Status::Ok();
}

}  // namespace

void AddPipelineCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto o = std::make_shared<PipelineOptions>();
  auto* grp = app.add_subcommand("pipeline", "the worker pipeline offline (no server)");
  grp->require_subcommand(1);
  auto* run = grp->add_subcommand("run", "process a drive log against a map directory in a throwaway store");
  run->add_option("--map", o->map_dir, "map directory (hdmapctl map build / import)")->required();
  run->add_option("--log", o->log, "drive log (.hdlog)")->required();
  run->add_flag("--diagnostics", o->diagnostics, "for each unreported cluster of disagreeing cells, why");
  run->add_flag("--review", o->review, "the review policy (default: auto-merge)");
  run->add_option("--threads", o->threads, "pipeline threads (0 = all cores)")->capture_default_str();
  run->add_option("--set", o->sets, "KEY=VALUE: a pipeline setting (hdmapd --describe-pipeline), repeatable");
  run->callback([o, &g, exit_code] {
    const Status s = Run(*o, g);
    *exit_code = s.ok() ? kExitOk : Fail(s);
  });
}

}  // namespace hdmap::cli
