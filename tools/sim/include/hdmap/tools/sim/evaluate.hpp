/// @file evaluate.hpp
/// @brief Scoring change regions and dynamic removal against the simulator's truth, with the
/// matching rule fixed in docs/benchmarks.md ("Pipeline"):
///  - a detected region matches a true change when their 3D axis-aligned boxes overlap with
///    IoU ≥ `min_iou`, or the region's centroid lies inside the true box dilated by `dilation_m`;
///    a change's boxes are its `before` and `after` boxes;
///  - a *moved* object is two truths: its removal at the old place (`before`) and its addition at
///    the new one (`after`), since they are two places where the map is wrong, 8–60 m apart (the
///    simulator's rule); every other change is one truth (an extension: `after`; a removal:
///    `before`; an addition: `after`);
///  - each truth matches at most one region (the best IoU, then the nearest centroid), and each
///    region at most one truth;
///  - recall counts only *observable* changes: those with at least `min_observed_voxels` mask
///    voxels this drive observed (the sim's mask statistics); a change never in view is not
///    something the drive could find (with DecidableMask: a change neither the map nor the drive
///    could tell is not either). Precision counts every region.
/// Dynamic removal: SA = static points kept / static points, DA = dynamic points removed /
/// dynamic points, AA = sqrt(SA · DA) (DynamicMap_Benchmark).
#pragma once

#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/tools/sim/changes.hpp"
#include "hdmap/tools/sim/mask.hpp"

namespace hdmap::tools::sim {

/// A detected region's box (map frame = sim_world when the map was built in it).
struct DetectedBox {
  core::Vec3 min = core::Vec3::Zero(), max = core::Vec3::Zero();
};

/// A true change as the scorer sees it.
struct TruthChange {
  uint32_t id = 0;
  std::string type;                ///< added, removed, moved, extended
  std::vector<DetectedBox> boxes;  ///< world AABBs of before / after
  uint32_t observed_voxels = 0;    ///< mask voxels this drive observed (moved-from: removed ones, moved-to: added)
};

struct MatchConfig {
  double min_iou = 0.1;
  double dilation_m = 0.5;
  uint32_t min_observed_voxels = 1;
};

struct MatchResult {
  size_t regions = 0, truths = 0, observable_truths = 0;
  size_t matched_regions = 0, matched_observable_truths = 0;
  double precision = 1.0;           ///< matched regions / regions (1 when there are none)
  double recall = 1.0;              ///< matched observable truths / observable truths (1 when none)
  std::vector<int> region_truth;    ///< per region: the matched change id, or -1
  std::vector<bool> truth_matched;  ///< per truth (input order): matched by a region (a moved object's halves apart)
};

/// Truth changes from the simulator's records and the drive's mask (observations).
std::vector<TruthChange> TruthFromRecords(const std::vector<ChangeRecord>& changes, const ChangeMask& mask);
/// The *decidable* part of a drive's mask: a voxel keeps the drive's observation count only
/// where the drive that built the map knew that voxel too (`base`: the same mask observed by the
/// mapping drive, SimConfig::observe_changes_from_base); elsewhere its count becomes 0. A change
/// is "the map is wrong here" only where the map held something to be wrong about: a removed
/// surface the mapping drive hit, an added one where it saw empty space. Regions also get their
/// observed_added / observed_removed recounted. INVALID_ARGUMENT when the two masks are not the
/// same voxels (different seeds or resolutions).
Result<ChangeMask> DecidableMask(const ChangeMask& drive, const ChangeMask& base);
/// Truth changes from a `changes.json` (docs/formats.md) and its `change_mask.csv` beside it
/// (observed voxel counts). Errors: NOT_FOUND, INVALID_ARGUMENT for a malformed file.
Result<std::vector<TruthChange>> ReadTruthChanges(const std::string& changes_json_path);

MatchResult MatchRegions(const std::vector<TruthChange>& truth, const std::vector<DetectedBox>& regions,
                         const MatchConfig& config = {});

/// 3D IoU of two axis-aligned boxes.
double BoxIoU(const DetectedBox& a, const DetectedBox& b);

}  // namespace hdmap::tools::sim
