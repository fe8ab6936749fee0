#include "hdmap/core/change/change_regions.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <map>
#include <unordered_map>

#include "hdmap/core/geometry/ray_traversal.hpp"

namespace hdmap::core {
namespace {

struct KeyHash {
  size_t operator()(const VoxelKey& k) const {
    uint64_t h = static_cast<uint32_t>(k.x());
    h = h * 0x9E3779B97F4A7C15ULL ^ static_cast<uint32_t>(k.y());
    h = h * 0x9E3779B97F4A7C15ULL ^ static_cast<uint32_t>(k.z());
    return static_cast<size_t>(h ^ (h >> 29));
  }
};

std::vector<VoxelKey> NeighbourOffsets(int connectivity) {
  std::vector<VoxelKey> out;
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz) {
        const int n = std::abs(dx) + std::abs(dy) + std::abs(dz);
        if (n == 0) continue;
        if (connectivity == 6 && n > 1) continue;
        if (connectivity == 18 && n > 2) continue;
        out.emplace_back(dx, dy, dz);
      }
  return out;
}

// A removed region of surface the logs that built the map hit in too few frames
// (ClusterConfig::removed_min_map_hits).
bool MapOnlyGlimpsed(const ChangeRegion& r, const ClusterConfig& config) {
  return r.type == ChangeType::kRemoved && r.map_hits > 0 && r.map_hits < config.removed_min_map_hits;
}

bool Compatible(ChangeType a, ChangeType b) { return a == b || a == ChangeType::kChanged || b == ChangeType::kChanged; }

void InsertSorted(std::vector<std::string>* v, const std::string& s) {
  auto it = std::lower_bound(v->begin(), v->end(), s);
  if (it == v->end() || *it != s) v->insert(it, s);
}

bool Contains(const std::vector<std::string>& v, const std::string& s) {
  return std::binary_search(v.begin(), v.end(), s);
}

}  // namespace

Result<std::vector<UnreportedCluster>> ExplainUnreported(const ChangeMask& mask, const ChangeConfig& change,
                                                         const ClusterConfig& cluster) {
  HDMAP_ASSIGN_OR_RETURN(std::vector<ChangeRegion> reported, ClusterChanges(mask, cluster));
  std::set<VoxelKey, bool (*)(const VoxelKey&, const VoxelKey&)> in_reported(&VoxelKeyLess);
  for (const auto& r : reported) in_reported.insert(r.cells.begin(), r.cells.end());
  // Disagreeing cells take part as "added" so that they cluster with the changed ones.
  std::vector<ChangeCell> cells = mask.cells();
  for (ChangeCell& c : cells) {
    if (c.disagrees && c.type == ChangeType::kNone) c.type = ChangeType::kAdded;
  }
  const ChangeMask all(mask.resolution(), mask.tile_size(), cells, mask.stats());
  ClusterConfig keep_all = cluster;
  keep_all.min_cells = 1;
  keep_all.min_support_looks = 0.0;
  keep_all.removed_min_map_hits = 0;
  HDMAP_ASSIGN_OR_RETURN(std::vector<ChangeRegion> clusters, ClusterChanges(all, keep_all));
  auto num = [](double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.3g", v);
    return std::string(b);
  };
  std::vector<UnreportedCluster> out;
  for (ChangeRegion& r : clusters) {
    bool reported_cell = false, changed = false;
    double best_ratio = 0.0, best_looks = 0.0;
    bool removed_side = false;
    for (const VoxelKey& k : r.cells) {
      reported_cell = reported_cell || in_reported.count(k) > 0;
      const ChangeCell* c = mask.Find(k);
      if (!c || c->observed_looks <= 0) continue;
      changed = changed || c->type != ChangeType::kNone;
      const double looks = c->type == ChangeType::kRemoved ? c->crossed_looks : c->unexplained_looks;
      if (looks / c->observed_looks > best_ratio) {
        best_ratio = looks / c->observed_looks;
        best_looks = looks;
        removed_side = c->type == ChangeType::kRemoved;
      }
    }
    if (reported_cell) continue;
    UnreportedCluster u;
    u.best_ratio = best_ratio;
    if (changed) {
      if (r.num_cells() < cluster.min_cells) {
        u.reasons.push_back("cluster.min_cells: " + std::to_string(r.num_cells()) + " < " +
                            std::to_string(cluster.min_cells));
      }
      if (r.support_looks < cluster.min_support_looks) {
        u.reasons.push_back("cluster.min_support_looks: " + num(r.support_looks) + " < " +
                            num(cluster.min_support_looks));
      }
      if (MapOnlyGlimpsed(r, cluster)) {
        u.reasons.push_back("cluster.removed_min_map_hits: " + std::to_string(r.map_hits) + " < " +
                            std::to_string(cluster.removed_min_map_hits));
      }
      if (u.reasons.empty()) u.reasons.push_back("dropped with the components it touched (cluster.min_cells)");
    } else {
      r.type = ChangeType::kNone;
      const double need = removed_side ? change.removed_min_ratio : change.added_min_ratio;
      if (best_ratio < need) {
        u.reasons.push_back(std::string(removed_side ? "change.removed_min_ratio: " : "change.added_min_ratio: ") +
                            num(best_ratio) + " < " + num(need));
      }
      if (best_looks < change.min_support_looks) {
        u.reasons.push_back("change.min_support_looks: " + num(best_looks) + " < " + num(change.min_support_looks));
      }
      if (u.reasons.empty()) u.reasons.push_back("change.min_support_frames or new visibility");
    }
    u.cluster = std::move(r);
    out.push_back(std::move(u));
  }
  return out;
}

double BoxIoU(const Vec3& a_min, const Vec3& a_max, const Vec3& b_min, const Vec3& b_max) {
  const Vec3 lo = a_min.cwiseMax(b_min), hi = a_max.cwiseMin(b_max);
  const Vec3 ext = (hi - lo).cwiseMax(0.0);
  const double inter = ext.prod();
  const double va = (a_max - a_min).cwiseMax(0.0).prod(), vb = (b_max - b_min).cwiseMax(0.0).prod();
  const double uni = va + vb - inter;
  return uni > 0.0 ? inter / uni : 0.0;
}

const char* RegionStatusName(RegionStatus s) {
  switch (s) {
    case RegionStatus::kCandidate:
      return "candidate";
    case RegionStatus::kConfirmed:
      return "confirmed";
    case RegionStatus::kDismissed:
      return "dismissed";
  }
  return "unknown";
}

Result<std::vector<ChangeRegion>> ClusterChanges(const ChangeMask& mask, const ClusterConfig& config) {
  if (config.connectivity != 6 && config.connectivity != 18 && config.connectivity != 26) {
    return Status::InvalidArgument("cluster: connectivity must be 6, 18 or 26");
  }
  if (config.min_cells < 1) return Status::InvalidArgument("cluster: min_cells must be >= 1");
  if (!(config.pure_type_share > 0.0 && config.pure_type_share <= 1.0)) {
    return Status::InvalidArgument("cluster: pure_type_share must be in (0, 1]");
  }
  if (!(config.merge_gap_m >= 0.0 && config.merge_gap_m <= 100.0)) {
    return Status::InvalidArgument("cluster: merge_gap_m must be in [0, 100]");
  }
  if (!(config.min_support_looks >= 0.0 && config.min_support_looks < 1e9)) {
    return Status::InvalidArgument("cluster: min_support_looks must be finite and >= 0");
  }
  const std::vector<ChangeCell> changes = mask.Changes();  // sorted by key
  const double res = mask.resolution();
  const TileGrid grid(mask.tile_size());
  const auto offsets = NeighbourOffsets(config.connectivity);
  auto index_of = [&](const VoxelKey& k) -> int64_t {
    auto it = std::lower_bound(changes.begin(), changes.end(), k,
                               [](const ChangeCell& c, const VoxelKey& key) { return VoxelKeyLess(c.key, key); });
    return it != changes.end() && it->key == k ? it - changes.begin() : -1;
  };
  std::vector<uint8_t> seen(changes.size(), 0);
  // 1. Connected components of touching cells, each with its cell box (in cell keys).
  struct Component {
    std::vector<size_t> members;
    VoxelKey lo, hi;
  };
  std::vector<Component> comps;
  for (size_t seed = 0; seed < changes.size(); ++seed) {
    if (seen[seed]) continue;
    std::vector<size_t> members;
    std::deque<size_t> queue{seed};
    seen[seed] = 1;
    while (!queue.empty()) {
      const size_t i = queue.front();
      queue.pop_front();
      members.push_back(i);
      for (const VoxelKey& o : offsets) {
        const int64_t j = index_of(changes[i].key + o);
        if (j >= 0 && !seen[static_cast<size_t>(j)]) {
          seen[static_cast<size_t>(j)] = 1;
          queue.push_back(static_cast<size_t>(j));
        }
      }
    }
    // Cells that are changes only beside others (ChangeCell::joined) make no region on their own.
    const auto own = std::count_if(members.begin(), members.end(), [&](size_t i) { return !changes[i].joined; });
    if (static_cast<size_t>(own) < config.min_cells) continue;
    Component c{std::move(members), changes[seed].key, changes[seed].key};
    for (size_t i : c.members) c.lo = c.lo.cwiseMin(changes[i].key), c.hi = c.hi.cwiseMax(changes[i].key);
    comps.push_back(std::move(c));
  }
  // 2. Components with cells at most merge_gap apart (empty cells between them on every axis) are
  // one change event (the walls of a removed building, a sign's plate and post). The distance is
  // between cells, not boxes: a large object's box must not swallow a small neighbour that sits
  // beside its corner (a rotated building's box reaches far past its walls).
  const int gap_cells = static_cast<int>(std::floor(config.merge_gap_m / res + 1e-9));
  if (config.merge_gap_m > 0.0 && comps.size() > 1) {
    const int reach = gap_cells + 1;  // Chebyshev distance between two cells this close
    auto boxes_close = [&](const Component& a, const Component& b) {
      for (int ax = 0; ax < 3; ++ax) {
        if (std::max(a.lo[ax] - b.hi[ax], b.lo[ax] - a.hi[ax]) > reach) return false;
      }
      return true;
    };
    auto bucket_of = [&](const VoxelKey& k) {
      return VoxelKey(static_cast<int>(std::floor(static_cast<double>(k.x()) / reach)),
                      static_cast<int>(std::floor(static_cast<double>(k.y()) / reach)),
                      static_cast<int>(std::floor(static_cast<double>(k.z()) / reach)));
    };
    // Cells of each component in buckets of `reach` cells: a cell within reach of another lies in
    // one of the 27 buckets around it.
    std::vector<std::unordered_map<VoxelKey, std::vector<VoxelKey>, KeyHash>> buckets(comps.size());
    for (size_t c = 0; c < comps.size(); ++c) {
      for (size_t i : comps[c].members) buckets[c][bucket_of(changes[i].key)].push_back(changes[i].key);
    }
    auto cells_close = [&](size_t a, size_t b) {
      if (comps[a].members.size() > comps[b].members.size()) std::swap(a, b);
      for (size_t i : comps[a].members) {
        const VoxelKey& k = changes[i].key;
        const VoxelKey bk = bucket_of(k);
        for (int dx = -1; dx <= 1; ++dx)
          for (int dy = -1; dy <= 1; ++dy)
            for (int dz = -1; dz <= 1; ++dz) {
              auto it = buckets[b].find(bk + VoxelKey(dx, dy, dz));
              if (it == buckets[b].end()) continue;
              for (const VoxelKey& o : it->second) {
                if ((o - k).cwiseAbs().maxCoeff() <= reach) return true;
              }
            }
      }
      return false;
    };
    std::vector<size_t> parent(comps.size());
    for (size_t i = 0; i < parent.size(); ++i) parent[i] = i;
    auto root = [&](size_t i) {
      while (parent[i] != i) i = parent[i] = parent[parent[i]];
      return i;
    };
    for (size_t a = 0; a < comps.size(); ++a) {
      for (size_t b = a + 1; b < comps.size(); ++b) {
        if (root(a) == root(b) || !boxes_close(comps[a], comps[b]) || !cells_close(a, b)) continue;
        parent[std::max(root(a), root(b))] = std::min(root(a), root(b));
      }
    }
    std::vector<Component> merged;
    std::vector<int64_t> slot(comps.size(), -1);
    for (size_t c = 0; c < comps.size(); ++c) {
      const size_t r = root(c);
      if (slot[r] < 0) {
        slot[r] = static_cast<int64_t>(merged.size());
        merged.push_back(Component{{}, comps[c].lo, comps[c].hi});
      }
      Component& m = merged[static_cast<size_t>(slot[r])];
      m.members.insert(m.members.end(), comps[c].members.begin(), comps[c].members.end());
      m.lo = m.lo.cwiseMin(comps[c].lo);
      m.hi = m.hi.cwiseMax(comps[c].hi);
    }
    comps = std::move(merged);
  }
  // Deterministic order: by smallest cell key.
  for (Component& c : comps) std::sort(c.members.begin(), c.members.end());  // key order
  std::sort(comps.begin(), comps.end(),
            [](const Component& a, const Component& b) { return a.members.front() < b.members.front(); });
  std::vector<ChangeRegion> regions;
  for (Component& comp : comps) {
    const std::vector<size_t>& members = comp.members;
    ChangeRegion r;
    r.bbox_min = Vec3::Constant(std::numeric_limits<double>::infinity());
    r.bbox_max = -r.bbox_min;
    Vec3 centre_sum = Vec3::Zero();
    double conf_sum = 0.0, weight = 0.0;
    for (size_t i : members) {
      const ChangeCell& c = changes[i];
      r.cells.push_back(c.key);
      const Vec3 lo = c.key.cast<double>() * res;
      r.bbox_min = r.bbox_min.cwiseMin(lo);
      r.bbox_max = r.bbox_max.cwiseMax(lo + Vec3::Constant(res));
      centre_sum += lo + Vec3::Constant(res / 2);
      r.cells_added += c.type == ChangeType::kAdded;
      r.cells_removed += c.type == ChangeType::kRemoved;
      r.cells_changed += c.type == ChangeType::kChanged;
      conf_sum += c.confidence * c.support_looks;
      weight += c.support_looks;
      r.supporting_frames = std::max(r.supporting_frames, c.support);
      r.support_looks = std::max(r.support_looks, c.support_looks);
      r.map_hits = std::max(r.map_hits, c.map_hits);
      if (c.first_support_ns != 0 && (r.first_seen_ns == 0 || c.first_support_ns < r.first_seen_ns)) {
        r.first_seen_ns = c.first_support_ns;
      }
      r.last_seen_ns = std::max(r.last_seen_ns, c.last_support_ns);
      const TileKey tk = grid.KeyOf(lo + Vec3::Constant(res / 2));
      if (std::find(r.tiles.begin(), r.tiles.end(), tk) == r.tiles.end()) r.tiles.push_back(tk);
    }
    std::sort(r.tiles.begin(), r.tiles.end());
    const double n = static_cast<double>(members.size());
    r.centroid = centre_sum / n;
    r.volume_m3 = n * res * res * res;
    r.confidence = weight > 0.0 ? conf_sum / weight : 0.0;
    // Changed cells (new points where the map had some surface, e.g. the road under a new box)
    // side with the other type when only one of added / removed is present.
    if (r.cells_removed == 0 && r.cells_added > 0 && r.cells_added >= r.cells_changed) {
      r.type = ChangeType::kAdded;
    } else if (r.cells_added == 0 && r.cells_removed > 0 && r.cells_removed >= r.cells_changed) {
      r.type = ChangeType::kRemoved;
    } else {
      const uint32_t best = std::max({r.cells_added, r.cells_removed, r.cells_changed});
      r.type = best >= config.pure_type_share * n && best != r.cells_changed
                   ? (best == r.cells_added ? ChangeType::kAdded : ChangeType::kRemoved)
                   : ChangeType::kChanged;
    }
    if (r.support_looks < config.min_support_looks || MapOnlyGlimpsed(r, config)) continue;
    regions.push_back(std::move(r));
  }
  return regions;
}

// ---------------------------------------------------------------------------------------------
// ChangeLedger

Status LedgerConfig::Validate() const {
  if (confirm_logs < 1) return Status::InvalidArgument("ledger: confirm_logs (K) must be >= 1");
  if (!(min_observed_looks >= 0.0 && min_observed_looks < 1e9)) {
    return Status::InvalidArgument("ledger: min_observed_looks must be finite and >= 0");
  }
  if (match_dilation_cells < 0 || match_dilation_cells > 8) {
    return Status::InvalidArgument("ledger: match_dilation_cells must be in [0, 8]");
  }
  if (!(match_iou > 0.0 && match_iou <= 1.0)) return Status::InvalidArgument("ledger: match_iou must be in (0, 1]");
  if (!(contradiction_share > 0.0 && contradiction_share <= 1.0)) {
    return Status::InvalidArgument("ledger: contradiction_share must be in (0, 1]");
  }
  return Status::Ok();
}

Result<ChangeLedger> ChangeLedger::Create(const LedgerConfig& config, double resolution) {
  HDMAP_RETURN_IF_ERROR(config.Validate());
  if (!(resolution > 0.0) || !std::isfinite(resolution))
    return Status::InvalidArgument("ledger: resolution must be > 0");
  return ChangeLedger(config, resolution);
}

Result<ChangeLedger> ChangeLedger::FromRegions(const LedgerConfig& config, double resolution,
                                               std::vector<TrackedRegion> regions,
                                               std::vector<std::string> applied_logs, uint64_t next_id) {
  HDMAP_ASSIGN_OR_RETURN(ChangeLedger ledger, Create(config, resolution));
  std::sort(regions.begin(), regions.end(), [](const TrackedRegion& a, const TrackedRegion& b) { return a.id < b.id; });
  for (size_t i = 0; i < regions.size(); ++i) {
    const TrackedRegion& r = regions[i];
    if (r.id == 0 || r.id >= next_id) return Status::InvalidArgument("ledger: region ids must be in [1, next_id)");
    if (i > 0 && regions[i - 1].id == r.id) return Status::InvalidArgument("ledger: duplicate region id");
    if (r.cells.empty()) return Status::InvalidArgument("ledger: region without cells");
    for (size_t c = 1; c < r.cells.size(); ++c) {
      if (!VoxelKeyLess(r.cells[c - 1].key, r.cells[c].key)) {
        return Status::InvalidArgument("ledger: region cells must be sorted and distinct");
      }
    }
    if (!std::is_sorted(r.supporting_logs.begin(), r.supporting_logs.end()) ||
        !std::is_sorted(r.contradicting_logs.begin(), r.contradicting_logs.end())) {
      return Status::InvalidArgument("ledger: region log lists must be sorted");
    }
  }
  ledger.regions_ = std::move(regions);
  ledger.applied_.insert(applied_logs.begin(), applied_logs.end());
  ledger.next_id_ = next_id;
  return ledger;
}

const TrackedRegion* ChangeLedger::Find(uint64_t id) const {
  auto it = std::lower_bound(regions_.begin(), regions_.end(), id,
                             [](const TrackedRegion& r, uint64_t v) { return r.id < v; });
  return it != regions_.end() && it->id == id ? &*it : nullptr;
}

TrackedRegion* ChangeLedger::Mutable(uint64_t id) { return const_cast<TrackedRegion*>(Find(id)); }

uint64_t ChangeLedger::RegionAt(const Vec3& p) const {
  if (!p.allFinite() || (p / resolution_).cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) return 0;
  const VoxelKey k = KeyOfPoint(p, resolution_);
  for (const TrackedRegion& r : regions_) {
    if (r.status == RegionStatus::kDismissed) continue;
    if ((p.array() < r.bbox_min.array()).any() || (p.array() > r.bbox_max.array()).any()) continue;
    auto it = std::lower_bound(
        r.cells.begin(), r.cells.end(), k,
        [](const TrackedRegion::CellLogs& c, const VoxelKey& key) { return VoxelKeyLess(c.key, key); });
    if (it != r.cells.end() && it->key == k) return r.id;
  }
  return 0;
}

Points ChangeLedger::TrackedCellCentres() const {
  std::vector<VoxelKey> keys;
  for (const TrackedRegion& r : regions_) {
    if (r.status == RegionStatus::kDismissed) continue;
    for (const auto& c : r.cells) keys.push_back(c.key);
  }
  std::sort(keys.begin(), keys.end(), VoxelKeyLess);
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  Points out;
  out.reserve(keys.size());
  for (const VoxelKey& k : keys) out.push_back(VoxelCentre(k, resolution_));
  return out;
}

Result<LedgerUpdate> ChangeLedger::AddLog(const std::string& log_id, const std::vector<ChangeRegion>& detections,
                                          const ChangeMask* observations) {
  if (log_id.empty()) return Status::InvalidArgument("ledger: empty log id");
  if (observations && std::abs(observations->resolution() - resolution_) > 1e-9) {
    return Status::InvalidArgument("ledger: the mask's resolution differs from the ledger's");
  }
  LedgerUpdate up;
  if (applied_.count(log_id)) {
    up.already_applied = true;
    return up;
  }
  const int d = config_.match_dilation_cells;
  std::set<uint64_t> touched, created;
  std::map<uint64_t, uint64_t> redirect;  // merged-away id -> the id it went into
  for (const ChangeRegion& det : detections) {
    // Index of the tracked (non-dismissed) cells, rebuilt per detection (regions merge).
    std::unordered_map<VoxelKey, uint64_t, KeyHash> owner;
    for (const TrackedRegion& r : regions_) {
      if (r.status == RegionStatus::kDismissed || !Compatible(r.type, det.type)) continue;
      for (const auto& c : r.cells) owner.emplace(c.key, r.id);
    }
    std::set<uint64_t> matches;
    for (const VoxelKey& k : det.cells) {
      for (int dx = -d; dx <= d; ++dx)
        for (int dy = -d; dy <= d; ++dy)
          for (int dz = -d; dz <= d; ++dz) {
            auto it = owner.find(k + VoxelKey(dx, dy, dz));
            if (it != owner.end()) matches.insert(it->second);
          }
    }
    for (const TrackedRegion& r : regions_) {
      if (r.status == RegionStatus::kDismissed || !Compatible(r.type, det.type)) continue;
      if (BoxIoU(r.bbox_min, r.bbox_max, det.bbox_min, det.bbox_max) >= config_.match_iou) matches.insert(r.id);
    }
    uint64_t target_id;
    if (matches.empty()) {
      TrackedRegion r;
      r.id = next_id_++;
      r.type = det.type;
      r.bbox_min = det.bbox_min;
      r.bbox_max = det.bbox_max;
      r.first_seen_ns = det.first_seen_ns;
      regions_.push_back(std::move(r));  // ids increase: regions_ stays sorted
      target_id = regions_.back().id;
      created.insert(target_id);
    } else {
      target_id = *matches.begin();  // the oldest
      TrackedRegion& target = *Mutable(target_id);
      for (auto it = std::next(matches.begin()); it != matches.end(); ++it) {
        const TrackedRegion& other = *Find(*it);
        // Merge another tracked region into the oldest: cells (max of log counts), logs, extent.
        std::map<VoxelKey, uint32_t, decltype(&VoxelKeyLess)> cells(&VoxelKeyLess);
        for (const auto& c : target.cells) cells[c.key] = c.logs;
        for (const auto& c : other.cells) cells[c.key] = std::max(cells[c.key], c.logs);
        target.cells.clear();
        for (const auto& [k, n] : cells) target.cells.push_back({k, n});
        for (const auto& l : other.supporting_logs) InsertSorted(&target.supporting_logs, l);
        for (const auto& l : other.contradicting_logs) InsertSorted(&target.contradicting_logs, l);
        target.bbox_min = target.bbox_min.cwiseMin(other.bbox_min);
        target.bbox_max = target.bbox_max.cwiseMax(other.bbox_max);
        if (other.type != target.type) target.type = ChangeType::kChanged;
        if (other.status == RegionStatus::kConfirmed) target.status = RegionStatus::kConfirmed;
        target.confidence = std::max(target.confidence, other.confidence);
        if (other.first_seen_ns != 0 && (target.first_seen_ns == 0 || other.first_seen_ns < target.first_seen_ns)) {
          target.first_seen_ns = other.first_seen_ns;
        }
        target.last_seen_ns = std::max(target.last_seen_ns, other.last_seen_ns);
        up.merged_away.push_back(*it);
        redirect[*it] = target_id;
      }
      for (auto it = std::next(matches.begin()); it != matches.end(); ++it) {
        regions_.erase(
            std::find_if(regions_.begin(), regions_.end(), [&](const TrackedRegion& r) { return r.id == *it; }));
        touched.erase(*it);
      }
    }
    // Merge the detection into the target: one more log for each of its cells.
    TrackedRegion& t = *Mutable(target_id);
    std::map<VoxelKey, uint32_t, decltype(&VoxelKeyLess)> cells(&VoxelKeyLess);
    for (const auto& c : t.cells) cells[c.key] = c.logs;
    for (const VoxelKey& k : det.cells) ++cells[k];
    t.cells.clear();
    for (const auto& [k, n] : cells) t.cells.push_back({k, n});
    if (!created.count(target_id) && det.type != t.type) t.type = ChangeType::kChanged;
    t.bbox_min = t.bbox_min.cwiseMin(det.bbox_min);
    t.bbox_max = t.bbox_max.cwiseMax(det.bbox_max);
    t.cells_added = det.cells_added;
    t.cells_removed = det.cells_removed;
    t.cells_changed = det.cells_changed;
    t.confidence = std::max(t.confidence, det.confidence);
    if (det.first_seen_ns != 0 && (t.first_seen_ns == 0 || det.first_seen_ns < t.first_seen_ns)) {
      t.first_seen_ns = det.first_seen_ns;
    }
    t.last_seen_ns = std::max(t.last_seen_ns, det.last_seen_ns);
    InsertSorted(&t.supporting_logs, log_id);
    touched.insert(target_id);
    up.region_of_detection.push_back(target_id);
  }
  // Regions merged away later in the loop: point the earlier detections at where they went.
  for (uint64_t& id : up.region_of_detection) {
    for (auto it = redirect.find(id); it != redirect.end(); it = redirect.find(id)) id = it->second;
  }
  for (uint64_t id : touched) {
    TrackedRegion& t = *Mutable(id);
    (created.count(id) ? up.created : up.updated).push_back(id);
    if (t.status == RegionStatus::kCandidate && t.supporting_logs.size() >= config_.confirm_logs) {
      t.status = RegionStatus::kConfirmed;
      up.confirmed.push_back(id);
    }
  }
  if (observations) {
    for (TrackedRegion& r : regions_) {
      if (touched.count(r.id) || r.status == RegionStatus::kDismissed) continue;
      size_t seen_unchanged = 0;
      for (const auto& c : r.cells) {
        const ChangeCell* oc = observations->Find(c.key);
        if (oc && oc->type == ChangeType::kNone && oc->observed_looks >= config_.min_observed_looks) ++seen_unchanged;
      }
      if (static_cast<double>(seen_unchanged) < config_.contradiction_share * static_cast<double>(r.cells.size())) {
        continue;
      }
      if (Contains(r.contradicting_logs, log_id)) continue;
      InsertSorted(&r.contradicting_logs, log_id);
      up.contradicted.push_back(r.id);
      if (r.status == RegionStatus::kCandidate && config_.dismiss_after_contradictions > 0 &&
          r.contradicting_logs.size() >= config_.dismiss_after_contradictions) {
        r.status = RegionStatus::kDismissed;
        up.dismissed.push_back(r.id);
      }
    }
  }
  applied_.insert(log_id);
  return up;
}

}  // namespace hdmap::core
