#include "hdmap/workers/pipeline_settings.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <sstream>

namespace hdmap::workers {
namespace {

constexpr double kBig = 1e6;

class Table {
 public:
  explicit Table(std::vector<PipelineSetting>* out) : out_(out) {}
  template <class T>
  void Add(const std::string& key, T* field, double min, double max, std::string doc) {
    out_->push_back({key, field, min, max, std::move(doc)});
  }
  void Flag(const std::string& key, bool* field, std::string doc) {
    out_->push_back({key, field, 0, 1, std::move(doc)});
  }

 private:
  std::vector<PipelineSetting>* out_;
};

std::string Num(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

std::string Range(double min, double max) {
  std::ostringstream o;
  o << "[" << min << ", " << max << "]";
  return o.str();
}

}  // namespace

std::string PipelineSetting::ValueText() const {
  return std::visit(
      [](auto* p) -> std::string {
        using T = std::remove_pointer_t<decltype(p)>;
        if constexpr (std::is_same_v<T, bool>) {
          return *p ? "true" : "false";
        } else {
          return Num(static_cast<double>(*p));
        }
      },
      field);
}

Status PipelineSetting::Set(double value) const {
  const std::string range = Range(min, max);
  if (!std::isfinite(value) || value < min || value > max) {
    return Status::InvalidArgument(Num(value) + " is outside " + range);
  }
  return std::visit(
      [&](auto* p) -> Status {
        using T = std::remove_pointer_t<decltype(p)>;
        if constexpr (std::is_same_v<T, double>) {
          *p = value;
        } else if constexpr (std::is_same_v<T, bool>) {
          if (value != 0 && value != 1) return Status::InvalidArgument("expected true or false");
          *p = value != 0;
        } else {
          if (value != std::floor(value)) return Status::InvalidArgument("expected an integer in " + range);
          *p = static_cast<T>(value);
        }
        return Status::Ok();
      },
      field);
}

std::vector<PipelineSetting> PipelineSettings(PipelineConfig* c) {
  std::vector<PipelineSetting> out;
  Table t(&out);
  t.Add("work_voxel_m", &c->work_voxel_m, 0, 10,
        "points after registration downsampled at this voxel size (m; 0: all)");
  t.Flag("remove_dynamic", &c->remove_dynamic, "remove dynamic points before change detection and merging");

  auto& r = c->registration;
  t.Add("registration.source_voxel_m", &r.source_voxel_m, 0.01, 10, "scan downsampling for the alignment (m)");
  t.Add("registration.min_range_m", &r.min_range_m, 0, 100, "points closer to the sensor are dropped (m)");
  t.Add("registration.max_range_m", &r.max_range_m, 1, 1000, "points farther from the sensor are dropped (m)");
  t.Add("registration.map_radius_m", &r.map_radius_m, 1, 1000,
        "map tiles within this x/y distance form the target (m)");
  t.Add("registration.min_map_cells", &r.min_map_cells, 0, kBig,
        "fewer finest-layer map cells there: rejected (no_map)");
  t.Add("registration.max_correction_m", &r.max_correction_m, 0.01, 100, "registered − predicted translation gate (m)");
  t.Add("registration.max_correction_deg", &r.max_correction_deg, 0.01, 180,
        "registered − predicted rotation gate (deg)");
  t.Add("registration.max_gnss_deviation_m", &r.max_gnss_deviation_m, 0.01, 1000,
        "a prediction farther than this from the GNSS prior is replaced by it (m)");
  t.Add("registration.min_nvtl", &r.min_nvtl, -kBig, kBig, "accepted frames need at least this NVTL");
  t.Add("registration.bootstrap_step_m", &r.bootstrap_step_m, 0.01, 100, "spacing of the bootstrap grid of starts (m)");
  t.Add("registration.bootstrap_steps", &r.bootstrap_steps, 0, 5, "bootstrap grid half-width in steps (0: prior only)");
  t.Add("registration.max_bootstrap_correction_m", &r.max_bootstrap_correction_m, 0.01, 100,
        "translation gate of bootstrap frames (m)");
  t.Add("registration.reset_after_rejections", &r.reset_after_rejections, 1, kBig,
        "this many rejections in a row end the motion chain");
  t.Add("registration.min_accepted_ratio", &r.min_accepted_ratio, 0, 1, "a log with a smaller accepted share fails");

  auto& n = r.ndt;
  t.Add("ndt.outlier_ratio", &n.outlier_ratio, 0, 0.99, "uniform outlier share of the NDT score mixture");
  t.Add("ndt.max_iterations", &n.max_iterations, 1, 1000, "Newton iterations per resolution level");
  t.Add("ndt.translation_epsilon_m", &n.translation_epsilon, 0, 1, "converged when a step moves less (m) ...");
  t.Add("ndt.rotation_epsilon_rad", &n.rotation_epsilon, 0, 1, "... and rotates less (rad)");
  t.Add("ndt.max_step_translation_m", &n.max_step_translation, 0.001, 100, "Newton step translation cap (m)");
  t.Add("ndt.max_step_rotation_rad", &n.max_step_rotation, 0.0001, 3.2, "Newton step rotation cap (rad)");
  t.Add("ndt.degeneracy_ratio", &n.degeneracy_ratio, 0, 1,
        "λmin/λmax of the marginal information below this: degenerate");
  t.Add("ndt.coarse_source_leaf_factor", &n.coarse_source_leaf_factor, 0, 10,
        "coarser levels downsample the scan at level resolution × this (0: off)");

  auto& d = c->dynamic;
  t.Add("dynamic.min_range_m", &d.min_range_m, 0, 100, "points closer to the sensor are ignored (m)");
  t.Add("dynamic.max_range_m", &d.max_range_m, 1, 1000, "no surface or hit beyond; rays truncated here (m)");
  t.Add("dynamic.eigenvalue_floor_ratio", &d.eigenvalue_floor_ratio, 1e-6, 1,
        "surface covariance eigenvalue floor × largest");
  t.Add("dynamic.sigma_floor_m", &d.sigma_floor_m, 1e-6, 10, "isotropic σ added to every surface (m)");
  t.Add("dynamic.min_gaussian_points", &d.min_gaussian_points, 1, kBig, "fewer points: an isotropic blob");
  t.Add("dynamic.sparse_sigma_m", &d.sparse_sigma_m, 1e-6, 10, "σ of a sparse voxel's blob (m)");
  t.Add("dynamic.planar_ratio", &d.planar_ratio, 0, 1, "eigenvalue ratio under which a surface is planar");
  t.Add("dynamic.crossing_sigma", &d.crossing_sigma, 1e-3, 100,
        "a ray crosses a surface within this Mahalanobis distance");
  t.Add("dynamic.co_miss_crossing_sigma", &d.co_miss_crossing_sigma, 1e-3, 100,
        "the same for co-misses (≥ crossing_sigma)");
  t.Add("dynamic.skip_voxels_before_hit", &d.skip_voxels_before_hit, 0, 16, "voxels before the end voxel never missed");
  t.Add("dynamic.surface_margin_m", &d.surface_margin_m, 0, 10, "grazing tolerance before a ray's end (m)");
  t.Add("dynamic.max_grazing_skip_m", &d.max_grazing_skip_m, 0, 1000, "cap of the grazing skip (m)");
  t.Add("dynamic.min_incidence_deg", &d.min_incidence_deg, 0, 89.9, "shallower crossings are grazing (deg)");
  t.Add("dynamic.hit_clearance_m", &d.hit_clearance_m, 0, 10, "no miss this close to a hit (m)");
  t.Add("dynamic.min_misses", &d.min_misses, 1, kBig, "a dynamic voxel was seen through in at least this many scans");
  t.Add("dynamic.min_miss_ratio", &d.min_miss_ratio, 0, 1, "... and in at least this share of its scans");
  t.Add("dynamic.grow_min_misses", &d.grow_min_misses, 1, kBig, "hysteresis: a neighbour joins with this many misses");
  t.Add("dynamic.grow_min_miss_ratio", &d.grow_min_miss_ratio, 0, 1, "... and this miss share");
  t.Add("dynamic.grow_iterations", &d.grow_iterations, 0, 16, "rounds of hysteresis growth");
  t.Add("dynamic.persistent_hit_share", &d.persistent_hit_share, 0, 1,
        "a voxel hit in this share of its scans stays static");
  t.Add("dynamic.min_mixed_scans", &d.min_mixed_scans, 1, kBig, "scans a voxel needs to be judged mixed");
  t.Add("dynamic.min_mixed_share", &d.min_mixed_share, 0, 1, "share of its scans a mixed voxel's static part needs");
  t.Add("dynamic.static_part_sigma", &d.static_part_sigma, 1e-3, 100,
        "in a mixed voxel, points this close to the static part stay");
  t.Add("dynamic.part_max_sigma_m", &d.part_max_sigma_m, 1e-6, 10, "σ cap of a mixed voxel's parts (m)");

  auto& g = c->change;
  t.Add("change.min_range_m", &g.min_range_m, 0, 100, "points closer to the sensor are ignored (m)");
  t.Add("change.max_range_m", &g.max_range_m, 1, 1000, "points and rays beyond are ignored (m)");
  t.Add("change.map_min_points", &g.map_min_points, 3, kBig, "map NDT voxels with fewer points are unknown");
  t.Add("change.eigenvalue_floor_ratio", &g.eigenvalue_floor_ratio, 1e-6, 1,
        "map covariance eigenvalue floor × largest");
  t.Add("change.sigma_floor_m", &g.sigma_floor_m, 1e-6, 10, "isotropic σ added to map Gaussians (m)");
  t.Add("change.occupancy_sigma", &g.occupancy_sigma, 1e-3, 100, "a Gaussian holds surface within this radius (σ)");
  t.Add("change.plane_thin_ratio", &g.plane_thin_ratio, 0, 1, "planes: λmin ≤ this × λmid");
  t.Add("change.pole_thin_ratio", &g.pole_thin_ratio, 0, 1, "poles: λmid ≤ this × λmax");
  t.Add("change.pole_max_tilt_deg", &g.pole_max_tilt_deg, 0, 90, "poles within this angle of vertical (deg)");
  t.Add("change.coverage_radius_m", &g.coverage_radius_m, 0, 100,
        "the map covers places with a Gaussian this close (m)");
  t.Add("change.explain_sigma", &g.explain_sigma, 1e-3, 100,
        "a point this close (Mahalanobis) to a map Gaussian is explained");
  t.Add("change.crossing_sigma", &g.crossing_sigma, 1e-3, 100, "a ray crosses a map Gaussian within this distance (σ)");
  t.Add("change.min_incidence_deg", &g.min_incidence_deg, 0, 89.9, "shallower crossings are ignored (deg)");
  t.Add("change.surface_margin_m", &g.surface_margin_m, 0, 10, "grazing zone before a ray's end (m)");
  t.Add("change.max_grazing_skip_m", &g.max_grazing_skip_m, 0, 1000, "cap of that zone (m)");
  t.Flag("change.ignore_disoccluded", &g.ignore_disoccluded, "newly visible surface is not an addition");
  t.Add("change.hit_clearance_m", &g.hit_clearance_m, 0, 10, "no crossing this close to a hit (m)");
  t.Add("change.mixed_min_map_hits", &g.mixed_min_map_hits, 0, kBig,
        "mixed cells are crossed only with this many map hits");
  t.Add("change.mixed_max_map_miss_ratio", &g.mixed_max_map_miss_ratio, 0, 1, "... and at most this map miss share");
  t.Add("change.mixed_max_range_m", &g.mixed_max_range_m, 0, 1000, "... by rays from within this range (m)");
  t.Flag("change.require_converged", &g.require_converged, "frames whose registration did not converge are skipped");
  t.Flag("change.reject_degenerate", &g.reject_degenerate, "frames with degenerate registration are skipped");
  t.Add("change.max_position_sigma_m", &g.max_position_sigma_m, 1e-6, 100,
        "frames less certain than this are skipped (m)");
  t.Add("change.max_rotation_sigma_rad", &g.max_rotation_sigma_rad, 1e-6, 3.2, "... or than this (rad)");
  t.Add("change.min_nvtl", &g.min_nvtl, 0, kBig, "frames below this NVTL are skipped (0: off)");
  t.Add("change.min_explained_ratio", &g.min_explained_ratio, 0, 1, "frames with fewer explained points are skipped");
  t.Add("change.min_tested_points", &g.min_tested_points, 0, kBig, "the explained-ratio gate needs this many points");
  t.Add("change.look_spacing_m", &g.look_spacing_m, 1e-3, 1000,
        "a frame weighs its sensor travel in looks of this (m)");
  t.Add("change.min_looks_per_frame", &g.min_looks_per_frame, 0, 1000, "... at least this (standstill)");
  t.Add("change.max_looks_per_frame", &g.max_looks_per_frame, 0, 1000, "... at most this (gaps)");
  t.Add("change.min_support_looks", &g.min_support_looks, 1e-3, 1e6, "looks supporting a change");
  t.Add("change.min_support_frames", &g.min_support_frames, 1, kBig, "... from at least this many frames");
  t.Flag("change.few_frames_join", &g.few_frames_join, "cells with the looks from fewer frames join a change they touch");
  t.Add("change.added_min_ratio", &g.added_min_ratio, 0, 1, "added: unexplained looks / observed looks");
  t.Add("change.removed_min_ratio", &g.removed_min_ratio, 0, 1, "removed: crossed looks / observed looks");
  t.Add("change.removed_max_prior_miss_ratio", &g.removed_max_prior_miss_ratio, 0, 1,
        "removed cells whose map evidence was already missed this often are not removals");
  t.Add("change.grow_ratio_factor", &g.grow_ratio_factor, 0, 1, "hysteresis: neighbours join at this × the ratios");
  t.Add("change.grow_min_looks", &g.grow_min_looks, 0, 1e6, "... with this many supporting looks");
  t.Add("change.changed_normal_angle_deg", &g.changed_normal_angle_deg, 0.1, 90,
        "a surface turned more is changed (deg)");
  t.Add("change.changed_min_points", &g.changed_min_points, 0, kBig, "log points a voxel needs for the normal test");
  t.Add("change.disagree_min_ratio", &g.disagree_min_ratio, 0, 1,
        "cells unexplained in this share of their looks are withheld from the merge (0: off)");
  t.Add("change.disagree_margin_m", &g.disagree_margin_m, 0, 10,
        "the log's cells up to this far below a disagreeing cell (and its 26 neighbours) go with it (m)");

  auto& k = c->cluster;
  t.Add("cluster.connectivity", &k.connectivity, 6, 26, "cell neighbourhood: 6, 18 or 26");
  t.Add("cluster.min_cells", &k.min_cells, 1, kBig, "smaller clusters are dropped");
  t.Add("cluster.pure_type_share", &k.pure_type_share, 0, 1, "share of cells that names a region's type");
  t.Add("cluster.merge_gap_m", &k.merge_gap_m, 0, 100, "regions this close are merged (m; 0: off)");
  t.Add("cluster.min_support_looks", &k.min_support_looks, 0, 1e6, "regions with less support (looks) are dropped");
  t.Add("cluster.removed_min_map_hits", &k.removed_min_map_hits, 0, kBig,
        "removed regions whose best cell the map hit in fewer frames are dropped (0: off)");

  auto& l = c->ledger;
  t.Add("ledger.match_dilation_cells", &l.match_dilation_cells, 0, 8, "tracked cells dilated this much when matching");
  t.Add("ledger.match_iou", &l.match_iou, 1e-6, 1, "or boxes overlapping this much");
  t.Add("ledger.contradiction_share", &l.contradiction_share, 1e-6, 1,
        "a log that saw this share of a region unchanged contradicts it");
  t.Add("ledger.min_observed_looks", &l.min_observed_looks, 0, 1e6, "... each cell seen in this many looks");
  t.Add("ledger.dismiss_after_contradictions", &l.dismiss_after_contradictions, 0, kBig,
        "contradicting logs that dismiss a region (0: never)");
  return out;
}

Status SetPipelineSetting(const std::string& kv, PipelineConfig* cfg) {
  const size_t eq = kv.find('=');
  if (eq == std::string::npos) return Status::InvalidArgument("a setting is key=value, got '" + kv + "'");
  const std::string key = kv.substr(0, eq), text = kv.substr(eq + 1);
  const auto table = PipelineSettings(cfg);
  auto it = std::find_if(table.begin(), table.end(), [&](const PipelineSetting& s) { return s.key == key; });
  if (it == table.end()) {
    return Status::InvalidArgument("unknown setting '" + key + "' (hdmapd --describe-pipeline lists them)");
  }
  double v = 0;
  if (text == "true" || text == "false") {
    v = text == "true" ? 1 : 0;
  } else {
    char* end = nullptr;
    v = std::strtod(text.c_str(), &end);
    if (text.empty() || end != text.c_str() + text.size()) {
      return Status::InvalidArgument(key + ": not a number: '" + text + "'");
    }
  }
  HDMAP_RETURN_IF_ERROR(it->Set(v).WithContext(key));
  return cfg->Validate();
}

std::string DescribePipelineSettings() {
  PipelineConfig defaults;
  std::ostringstream o;
  o << "| key | default | range | meaning |\n|---|---|---|---|\n";
  for (const auto& s : PipelineSettings(&defaults)) {
    const bool flag = std::holds_alternative<bool*>(s.field);
    o << "| `" << s.key << "` | " << s.ValueText() << " | " << (flag ? std::string("true, false") : Range(s.min, s.max))
      << " | " << s.doc << " |\n";
  }
  return o.str();
}

}  // namespace hdmap::workers
