/// @file change_regions.hpp
/// @brief Change regions: the changed cells of a ChangeMask clustered into connected regions
/// (the entries of a change report), and the ledger that keeps them across drive logs.
///
/// **Clustering** (`ClusterChanges`): changed cells (any type) that touch (26-neighbourhood at
/// the evidence resolution, or 6 / 18) form one region, so a box that moved a little is one
/// region. Its type: *added* when it has added cells, no removed ones and no more changed than
/// added ones (a new box on the road: its foot is "changed" road), *removed* symmetrically,
/// else the type of at least `pure_type_share` of its cells, else *changed* (an object that
/// moved a little or turned: removed, added and changed cells side by side). Regions with fewer than `min_cells`
/// cells are dropped (isolated cells are noise more often than change). Regions with cells at
/// most `merge_gap_m` apart are then merged (one change event seen in pieces: the walls of a
/// removed building, a sign's plate and post; the gap is measured between cells, not boxes, so
/// a car beside the corner of a large rotated building's box stays apart), and regions whose best cell has less than
/// `min_support_looks` looks of support are dropped (glimpses), as are removed regions of surface
/// the map itself only glimpsed (`removed_min_map_hits`). Geometry is in the map
/// frame: the axis-aligned box of the cells, the mean of the cell centres (the worker turns it
/// into lat/lon with the map projector), the volume of the cells (cells × resolution³: the
/// observed, surface-bearing volume, not the box's), and the map tiles the cells lie in.
///
/// **Persistence across drives** (`ChangeLedger`): the regions of each log are matched to the
/// regions already tracked. A detection matches a tracked region when their types are compatible
/// (equal, or either is *changed*) and they share a cell after dilating the tracked cells by
/// `match_dilation_cells`, or their boxes overlap with IoU ≥ `match_iou`. A match keeps the
/// tracked region's id and merges the detection's cells into it (per-cell log counts), a
/// detection matching several tracked regions merges them into the oldest; an unmatched
/// detection starts a new *candidate*. A region is *confirmed* once `confirm_logs` (K) distinct
/// logs supported it (K = 1: confirmed at once). With a log's ChangeMask, tracked regions the log
/// observed well but found unchanged count that log as *contradicting* (reported; optionally a
/// candidate is dismissed after `dismiss_after_contradictions` such logs). For that the log's
/// accumulator must know the tracked cells up front: seed it with TrackedCellCentres(). Adding a log twice is
/// a no-op (idempotent jobs). The ledger is plain data: the worker persists it through the store
/// (`regions()`, `FromRegions`), core does no I/O.
///
/// Deterministic: regions are ordered by their smallest cell key; ids increase in creation order.
#pragma once

#include <cstdint>
#include <set>
#include <string>
#include <vector>

#include "hdmap/core/change/change_accumulator.hpp"
#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::core {

struct ClusterConfig {
  int connectivity = 26;         ///< 6, 18 or 26
  uint32_t min_cells = 3;        ///< smaller clusters are dropped
  double pure_type_share = 0.8;  ///< share of cells that names a region's type; else kChanged
  /// Regions (after the min_cells drop) with a cell of one and a cell of the other separated by
  /// at most this many metres of empty cells on every axis are merged into one (transitively):
  /// one change event seen as several pieces (the walls of a removed building and the ground they uncovered, a
  /// sign's plate and post). 0 disables. Rounded down to whole cells.
  double merge_gap_m = 2.0;
  /// Regions whose best-supported cell has less support, in looks (ChangeConfig: 1 look = 1 m of
  /// sensor travel), are dropped (after merging): a surface glimpsed through a gap from a short
  /// stretch of road is weaker evidence than the cells' own thresholds can tell. 0 keeps all.
  double min_support_looks = 20.0;
  /// Removed regions whose best-known cell the logs that built the map hit in fewer frames
  /// (ChangeCell::map_hits) are dropped: the map only glimpsed that surface, so seeing through
  /// it now is no stronger evidence. Regions without map evidence (a map built without an
  /// evidence layer) are not judged. 0 keeps all.
  uint32_t removed_min_map_hits = 4;
};

/// One change region of one log.
struct ChangeRegion {
  ChangeType type = ChangeType::kNone;
  Vec3 bbox_min = Vec3::Zero(), bbox_max = Vec3::Zero();  ///< map frame (m), union of the cell boxes
  Vec3 centroid = Vec3::Zero();                           ///< mean of the cell centres, map frame (m)
  double volume_m3 = 0.0;                                 ///< cells × resolution³
  uint32_t cells_added = 0, cells_removed = 0, cells_changed = 0;
  double confidence = 0.0;         ///< support-weighted mean of the cells' confidences
  uint32_t supporting_frames = 0;  ///< support of the best-supported cell (a lower bound on the frames)
  double support_looks = 0.0;      ///< support of the best-supported cell, in looks
  uint32_t map_hits = 0;           ///< the most map evidence hits of a cell (ChangeCell::map_hits)
  int64_t first_seen_ns = 0, last_seen_ns = 0;
  std::vector<TileKey> tiles;   ///< tiles the cells lie in, sorted
  std::vector<VoxelKey> cells;  ///< sorted keys at the mask's resolution
  uint32_t num_cells() const { return static_cast<uint32_t>(cells.size()); }
};

/// Clusters the changed cells of `mask`. Errors: INVALID_ARGUMENT for a bad config.
Result<std::vector<ChangeRegion>> ClusterChanges(const ChangeMask& mask, const ClusterConfig& config = {});

/// A cluster of a mask's disagreeing cells that ClusterChanges did not report, and why.
struct UnreportedCluster {
  ChangeRegion cluster;  ///< its geometry; type kNone when it holds only disagreeing cells
  /// The thresholds it failed, each as "name: value < threshold" (e.g. "cluster.min_support_looks:
  /// 12.0 < 20"); for a cluster of disagreeing cells only, the change thresholds its best cell
  /// failed.
  std::vector<std::string> reasons;
  double best_ratio = 0.0;  ///< the best cell's unexplained (or crossed) looks / observed looks
};

/// Why the cells that disagree with the map (removed cells and ChangeCell::disagrees) were not
/// reported: they are clustered with `cluster` but keeping every size and support, and each
/// cluster that shares no cell with ClusterChanges(mask, cluster) is returned with the thresholds
/// it missed. For `hdmapctl pipeline run --diagnostics`. Errors: ClusterChanges's.
Result<std::vector<UnreportedCluster>> ExplainUnreported(const ChangeMask& mask, const ChangeConfig& change,
                                                         const ClusterConfig& cluster);

/// 3D IoU of two axis-aligned boxes (0 when either is empty).
double BoxIoU(const Vec3& a_min, const Vec3& a_max, const Vec3& b_min, const Vec3& b_max);

enum class RegionStatus : uint8_t { kCandidate = 0, kConfirmed = 1, kDismissed = 2 };
const char* RegionStatusName(RegionStatus s);

/// A region tracked across logs.
struct TrackedRegion {
  uint64_t id = 0;
  ChangeType type = ChangeType::kNone;
  RegionStatus status = RegionStatus::kCandidate;
  struct CellLogs {
    VoxelKey key;
    uint32_t logs = 0;  ///< logs that flagged this cell
  };
  std::vector<CellLogs> cells;  ///< sorted by key
  Vec3 bbox_min = Vec3::Zero(), bbox_max = Vec3::Zero();
  uint32_t cells_added = 0, cells_removed = 0, cells_changed = 0;  ///< of the latest merged detections
  std::vector<std::string> supporting_logs;                        ///< sorted, distinct
  std::vector<std::string> contradicting_logs;                     ///< sorted, distinct
  double confidence = 0.0;                                         ///< the best detection's
  int64_t first_seen_ns = 0, last_seen_ns = 0;
};

struct LedgerConfig {
  uint32_t confirm_logs = 2;     ///< K: logs that confirm a region (≥ 1)
  int match_dilation_cells = 1;  ///< tracked cells dilated by this many cells when matching
  double match_iou = 0.1;        ///< or boxes overlapping this much
  double contradiction_share =
      0.5;  ///< a log contradicts a region when it observed this share of its cells unchanged ...
  double min_observed_looks = 3.0;            ///< ... each in at least this many looks
  uint32_t dismiss_after_contradictions = 0;  ///< 0: never dismiss automatically
  Status Validate() const;
};

/// What one AddLog did.
struct LedgerUpdate {
  bool already_applied = false;               ///< the log was added before: nothing changed
  std::vector<uint64_t> region_of_detection;  ///< per input detection: the tracked id it now belongs to
  std::vector<uint64_t> created, updated, confirmed, merged_away, contradicted, dismissed;
};

class ChangeLedger {
 public:
  /// An empty ledger for cells of `resolution` (m). Errors: INVALID_ARGUMENT for a bad config.
  static Result<ChangeLedger> Create(const LedgerConfig& config, double resolution);
  /// Rebuilds a ledger from stored regions and log ids. Errors: INVALID_ARGUMENT for duplicate or
  /// zero ids, unsorted cells or a bad config.
  static Result<ChangeLedger> FromRegions(const LedgerConfig& config, double resolution,
                                          std::vector<TrackedRegion> regions, std::vector<std::string> applied_logs,
                                          uint64_t next_id);

  /// Adds one log's detections (ClusterChanges of its mask). `observations` (optional, the same
  /// log's mask) lets unmatched tracked regions count the log as contradicting. Errors:
  /// INVALID_ARGUMENT for an empty log id or a mask of another resolution.
  Result<LedgerUpdate> AddLog(const std::string& log_id, const std::vector<ChangeRegion>& detections,
                              const ChangeMask* observations = nullptr);

  /// Tracked regions, sorted by id.
  const std::vector<TrackedRegion>& regions() const { return regions_; }
  const TrackedRegion* Find(uint64_t id) const;
  /// The id of the non-dismissed region holding p's cell (map frame), or 0.
  uint64_t RegionAt(const Vec3& p) const;
  /// Centres (map frame) of the cells of every non-dismissed region, sorted by key: seed the next
  /// log's ChangeAccumulator with them (SeedCells) so that it observes those cells even where it
  /// sees only free space (an added object gone again), which is what lets it contradict.
  Points TrackedCellCentres() const;
  const std::set<std::string>& applied_logs() const { return applied_; }
  uint64_t next_id() const { return next_id_; }
  double resolution() const { return resolution_; }

 private:
  ChangeLedger(const LedgerConfig& config, double resolution) : config_(config), resolution_(resolution) {}
  TrackedRegion* Mutable(uint64_t id);
  LedgerConfig config_;
  double resolution_ = 0.5;
  std::vector<TrackedRegion> regions_;
  std::set<std::string> applied_;
  uint64_t next_id_ = 1;
};

}  // namespace hdmap::core
