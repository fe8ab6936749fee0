#include "hdmap/tools/sim/evaluate.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

namespace hdmap::tools::sim {
namespace {

using core::Vec3;

DetectedBox AabbOf(const OrientedBox& b) {
  const double c = std::abs(std::cos(b.yaw)), s = std::abs(std::sin(b.yaw));
  const Vec3 h(c * b.half.x() + s * b.half.y(), s * b.half.x() + c * b.half.y(), b.half.z());
  return {b.center - h, b.center + h};
}

bool Inside(const Vec3& p, const DetectedBox& b, double d) {
  return (p.array() >= b.min.array() - d).all() && (p.array() <= b.max.array() + d).all();
}

// A moved object: two truths, its removal at the old place (the change's observed removed
// voxels) and its addition at the new one (the observed added voxels).
void SplitMoved(TruthChange t, uint32_t observed_added, uint32_t observed_removed, std::vector<TruthChange>* out) {
  if (t.type != "moved" || t.boxes.size() != 2) {
    out->push_back(std::move(t));
    return;
  }
  TruthChange before = t, after = t;
  before.type = "moved-from";
  before.boxes = {t.boxes[0]};
  before.observed_voxels = observed_removed;
  after.type = "moved-to";
  after.boxes = {t.boxes[1]};
  after.observed_voxels = observed_added;
  out->push_back(std::move(before));
  out->push_back(std::move(after));
}

}  // namespace

double BoxIoU(const DetectedBox& a, const DetectedBox& b) {
  const Vec3 lo = a.min.cwiseMax(b.min), hi = a.max.cwiseMin(b.max);
  if ((hi.array() <= lo.array()).any()) return 0.0;
  const double inter = (hi - lo).prod();
  const double va = (a.max - a.min).prod(), vb = (b.max - b.min).prod();
  return inter / (va + vb - inter);
}

std::vector<TruthChange> TruthFromRecords(const std::vector<ChangeRecord>& changes, const ChangeMask& mask) {
  std::map<uint32_t, uint32_t> added, removed;
  for (const auto& v : mask.voxels) {
    if (v.observations > 0) ++(v.change == VoxelChange::kAdded ? added : removed)[v.change_id];
  }
  std::vector<TruthChange> out;
  for (const auto& c : changes) {
    TruthChange t;
    t.id = c.id;
    t.type = std::string(ChangeTypeName(c.type));
    if (c.has_before) t.boxes.push_back(AabbOf(c.before));
    if (c.has_after) t.boxes.push_back(AabbOf(c.after));
    t.observed_voxels = added[c.id] + removed[c.id];
    SplitMoved(std::move(t), added[c.id], removed[c.id], &out);
  }
  return out;
}

Result<std::vector<TruthChange>> ReadTruthChanges(const std::string& path) {
  std::ifstream in(path);
  if (!in) return Status::NotFound("cannot read " + path);
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    return Status::InvalidArgument(path + ": not JSON: " + e.what());
  }
  if (!j.is_object() || j.value("format", "") != "hdmap-sim-changes" || !j.contains("changes") ||
      !j["changes"].is_array()) {
    return Status::InvalidArgument(path + ": not an hdmap-sim-changes file");
  }
  std::vector<TruthChange> out;
  try {
    for (const auto& c : j["changes"]) {
      TruthChange t;
      t.id = c.at("id").get<uint32_t>();
      t.type = c.at("type").get<std::string>();
      for (const char* key : {"before", "after"}) {
        if (!c.contains(key) || c[key].is_null()) continue;
        OrientedBox b;
        const auto& o = c[key];
        for (int i = 0; i < 3; ++i) {
          b.center[i] = o.at("center").at(i).get<double>();
          b.half[i] = 0.5 * o.at("size").at(i).get<double>();
        }
        b.yaw = o.at("yaw_rad").get<double>();
        t.boxes.push_back(AabbOf(b));
      }
      const auto& m = c.at("mask");
      const uint32_t oa = m.value("observed_added_voxels", 0u), orm = m.value("observed_removed_voxels", 0u);
      t.observed_voxels = oa + orm;
      SplitMoved(std::move(t), oa, orm, &out);
    }
  } catch (const std::exception& e) {
    return Status::InvalidArgument(path + ": malformed change record: " + e.what());
  }
  return out;
}

Result<ChangeMask> DecidableMask(const ChangeMask& drive, const ChangeMask& base) {
  if (drive.voxels.size() != base.voxels.size() || drive.regions.size() != base.regions.size() ||
      drive.resolution_m != base.resolution_m) {
    return Status::InvalidArgument("decidable mask: the drive's and the base drive's masks differ (" +
                                   std::to_string(drive.voxels.size()) + " vs " + std::to_string(base.voxels.size()) +
                                   " voxels)");
  }
  ChangeMask out = drive;
  for (size_t i = 0; i < out.voxels.size(); ++i) {
    MaskVoxel& v = out.voxels[i];
    const MaskVoxel& b = base.voxels[i];
    if (v.ix != b.ix || v.iy != b.iy || v.iz != b.iz || v.change != b.change || v.change_id != b.change_id) {
      return Status::InvalidArgument("decidable mask: voxel " + std::to_string(i) + " differs between the masks");
    }
    if (b.observations == 0) v.observations = 0;
  }
  CountObserved(&out);
  return out;
}

MatchResult MatchRegions(const std::vector<TruthChange>& truth, const std::vector<DetectedBox>& regions,
                         const MatchConfig& config) {
  MatchResult r;
  r.regions = regions.size();
  r.truths = truth.size();
  r.region_truth.assign(regions.size(), -1);
  // Candidate pairs, best first: higher IoU, then nearer centroid.
  struct Pair {
    size_t region, truth;
    double iou, dist;
  };
  std::vector<Pair> pairs;
  for (size_t i = 0; i < regions.size(); ++i) {
    const Vec3 c = 0.5 * (regions[i].min + regions[i].max);
    for (size_t t = 0; t < truth.size(); ++t) {
      double best_iou = 0.0, best_dist = INFINITY;
      bool ok = false;
      for (const auto& b : truth[t].boxes) {
        const double iou = BoxIoU(regions[i], b);
        const bool inside = Inside(c, b, config.dilation_m);
        if (iou >= config.min_iou || inside) {
          ok = true;
          best_iou = std::max(best_iou, iou);
          best_dist = std::min(best_dist, (c - 0.5 * (b.min + b.max)).norm());
        }
      }
      if (ok) pairs.push_back({i, t, best_iou, best_dist});
    }
  }
  std::sort(pairs.begin(), pairs.end(),
            [](const Pair& a, const Pair& b) { return a.iou != b.iou ? a.iou > b.iou : a.dist < b.dist; });
  std::vector<bool> truth_used(truth.size(), false);
  for (const auto& p : pairs) {
    if (r.region_truth[p.region] >= 0 || truth_used[p.truth]) continue;
    r.region_truth[p.region] = static_cast<int>(truth[p.truth].id);
    truth_used[p.truth] = true;
  }
  r.truth_matched = truth_used;
  for (size_t i = 0; i < regions.size(); ++i) r.matched_regions += r.region_truth[i] >= 0;
  for (size_t t = 0; t < truth.size(); ++t) {
    if (truth[t].observed_voxels < config.min_observed_voxels) continue;
    ++r.observable_truths;
    r.matched_observable_truths += truth_used[t];
  }
  if (r.regions > 0) r.precision = static_cast<double>(r.matched_regions) / static_cast<double>(r.regions);
  if (r.observable_truths > 0) {
    r.recall = static_cast<double>(r.matched_observable_truths) / static_cast<double>(r.observable_truths);
  }
  return r;
}

}  // namespace hdmap::tools::sim
