#include "hdmap/core/tile/tile.hpp"

#include <openvdb/openvdb.h>

#include <algorithm>
#include <cmath>

namespace hdmap::core {
namespace {

// Tile layers use a shallower tree than OpenVDB's default 5-4-3: root -> 16³ internal -> 8³
// leaf (128 voxels per internal node, about one tile). The default's 32³ top node costs a
// 256 KB zeroed allocation per layer per tile, which dominated decoding small tiles (measured:
// 1.4 MB memset per 3-layer tile).
using IndexTree = openvdb::tree::Tree3<int32_t, 4, 3>::Type;
using IndexGrid = openvdb::Grid<IndexTree>;

openvdb::Coord ToCoord(const VoxelKey& k) { return openvdb::Coord(k.x(), k.y(), k.z()); }

bool KeyLess(const VoxelKey& a, const VoxelKey& b) {
  if (a.x() != b.x()) return a.x() < b.x();
  if (a.y() != b.y()) return a.y() < b.y();
  return a.z() < b.z();
}

bool Divides(double res, double size) {
  const double q = size / res;
  return std::abs(q - std::round(q)) < 1e-9 * q;
}

// Sparse voxel store: an OpenVDB index grid over packed key/value arrays. Cells are never
// removed from the arrays (a subtracted-to-zero voxel stays with a zero value and is skipped).
template <typename V>
struct Sparse {
  double res = 1.0;
  IndexGrid::Ptr index = IndexGrid::create(-1);
  std::vector<VoxelKey> keys;
  std::vector<V> values;

  Sparse() = default;
  explicit Sparse(double r) : res(r) {}
  Sparse(const Sparse& o) : res(o.res), index(o.index->deepCopy()), keys(o.keys), values(o.values) {}
  Sparse& operator=(const Sparse& o) {
    if (this != &o) {
      res = o.res;
      index = o.index->deepCopy();
      keys = o.keys;
      values = o.values;
    }
    return *this;
  }

  template <typename Acc>
  V& At(Acc& acc, const VoxelKey& k) {
    const openvdb::Coord c = ToCoord(k);
    int32_t i = acc.getValue(c);
    if (i < 0) {
      i = static_cast<int32_t>(values.size());
      acc.setValue(c, i);
      keys.push_back(k);
      values.emplace_back();
    }
    return values[static_cast<size_t>(i)];
  }
  const V* Find(const VoxelKey& k) const {
    const int32_t i = index->tree().getValue(ToCoord(k));
    return i < 0 ? nullptr : &values[static_cast<size_t>(i)];
  }
};

bool NonEmpty(const VoxelStats& s) { return s.count > 0; }
bool NonEmpty(const EvidenceCell& e) { return e.hits > 0 || e.misses > 0; }

}  // namespace

Status TileConfig::Validate() const {
  if (!(tile_size > 0.0) || !std::isfinite(tile_size)) return Status::InvalidArgument("tile_size must be > 0");
  if (ndt_resolutions.empty()) return Status::InvalidArgument("ndt_resolutions must not be empty");
  std::vector<double> all = ndt_resolutions;
  all.push_back(evidence_resolution);
  for (double r : all) {
    if (!(r > 0.0) || !std::isfinite(r)) return Status::InvalidArgument("resolutions must be > 0");
    if (!Divides(r, tile_size)) {
      return Status::InvalidArgument("resolution " + std::to_string(r) + " does not divide tile_size " +
                                     std::to_string(tile_size));
    }
  }
  return Status::Ok();
}

TileKey TileGrid::KeyOf(double x, double y) const {
  return {static_cast<int32_t>(std::floor(x / size_)), static_cast<int32_t>(std::floor(y / size_))};
}

std::vector<TileKey> TileGrid::Neighbors(TileKey k, int radius) const {
  std::vector<TileKey> out;
  for (int dx = -radius; dx <= radius; ++dx)
    for (int dy = -radius; dy <= radius; ++dy)
      if (dx != 0 || dy != 0) out.push_back({k.ix + dx, k.iy + dy});
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<TileKey> TileGrid::KeysInBox(double min_x, double min_y, double max_x, double max_y) const {
  std::vector<TileKey> out;
  if (!(min_x <= max_x) || !(min_y <= max_y)) return out;
  const TileKey a = KeyOf(min_x, min_y), b = KeyOf(max_x, max_y);
  for (int32_t ix = a.ix; ix <= b.ix; ++ix)
    for (int32_t iy = a.iy; iy <= b.iy; ++iy) out.push_back({ix, iy});
  return out;
}

struct Tile::Impl {
  std::vector<Sparse<VoxelStats>> layers;
  Sparse<EvidenceCell> evidence;
};

Tile::Tile(TileKey key, const TileConfig& config) : key_(key), config_(config), impl_(std::make_unique<Impl>()) {
  for (double r : config_.ndt_resolutions) impl_->layers.emplace_back(r);
  impl_->evidence = Sparse<EvidenceCell>(config_.evidence_resolution);
}
Tile::~Tile() = default;
Tile::Tile(const Tile& o)
    : key_(o.key_), config_(o.config_), impl_(std::make_unique<Impl>(*o.impl_)), provenance_(o.provenance_) {}
Tile& Tile::operator=(const Tile& o) {
  if (this != &o) {
    key_ = o.key_;
    config_ = o.config_;
    impl_ = std::make_unique<Impl>(*o.impl_);
    provenance_ = o.provenance_;
  }
  return *this;
}
Tile::Tile(Tile&&) noexcept = default;
Tile& Tile::operator=(Tile&&) noexcept = default;

bool Tile::Owns(const VoxelKey& k, double res) const {
  const double cx = (k.x() + 0.5) * res, cy = (k.y() + 0.5) * res;
  return TileGrid(config_.tile_size).KeyOf(cx, cy) == key_;
}

size_t Tile::InsertPoints(const Points& pts, const std::string& job_id) {
  size_t skipped = 0, added = 0;
  std::vector<IndexGrid::Accessor> accs;
  for (auto& l : impl_->layers) accs.push_back(l.index->getAccessor());
  const TileGrid grid(config_.tile_size);
  for (const Vec3& p : pts) {
    if (!p.allFinite() || grid.KeyOf(p) != key_) {
      ++skipped;
      continue;
    }
    for (size_t li = 0; li < impl_->layers.size(); ++li) {
      auto& layer = impl_->layers[li];
      const Vec3 r = p / layer.res;
      const VoxelKey k(static_cast<int>(std::floor(r.x())), static_cast<int>(std::floor(r.y())),
                       static_cast<int>(std::floor(r.z())));
      const Vec3 centre = (k.cast<double>() + Vec3::Constant(0.5)) * layer.res;
      layer.At(accs[li], k).Add(p - centre);
    }
    ++added;
  }
  if (added > 0) provenance_[job_id] += added;
  return skipped;
}

Status Tile::AddStats(size_t layer, const VoxelKey& key, const VoxelStats& stats) {
  if (layer >= impl_->layers.size()) return Status::InvalidArgument("no NDT layer " + std::to_string(layer));
  auto& l = impl_->layers[layer];
  if (!Owns(key, l.res)) return Status::InvalidArgument("voxel outside the tile");
  // Unregistered accessor: registering one (a concurrent hash map insert) cost more than the
  // lookup when a decoder adds cells one by one; it lives only for this call.
  openvdb::tree::ValueAccessor<IndexTree, false> acc(l.index->tree());
  l.At(acc, key).Merge(stats);
  return Status::Ok();
}

Status Tile::AddStats(size_t layer, const std::vector<KeyedStats>& cells) {
  if (layer >= impl_->layers.size()) return Status::InvalidArgument("no NDT layer " + std::to_string(layer));
  auto& l = impl_->layers[layer];
  for (const auto& c : cells) {
    if (!Owns(c.key, l.res)) return Status::InvalidArgument("voxel outside the tile");
  }
  openvdb::tree::ValueAccessor<IndexTree, false> acc(l.index->tree());  // lives for this call only
  for (const auto& c : cells) l.At(acc, c.key).Merge(c.stats);
  return Status::Ok();
}

Status Tile::AddEvidence(const VoxelKey& key, const EvidenceCell& cell) {
  auto& e = impl_->evidence;
  if (!Owns(key, e.res)) return Status::InvalidArgument("evidence voxel outside the tile");
  openvdb::tree::ValueAccessor<IndexTree, false> acc(e.index->tree());  // as in AddStats
  e.At(acc, key).Merge(cell);
  return Status::Ok();
}

void Tile::AddProvenance(const std::string& job_id, uint64_t observations) { provenance_[job_id] += observations; }

Status Tile::Merge(const Tile& o) {
  if (o.key_ != key_) return Status::FailedPrecondition("merging tiles with different keys");
  if (o.config_.ndt_resolutions != config_.ndt_resolutions ||
      o.config_.evidence_resolution != config_.evidence_resolution || o.config_.tile_size != config_.tile_size) {
    return Status::FailedPrecondition("merging tiles with different layer configurations");
  }
  for (size_t li = 0; li < impl_->layers.size(); ++li) {
    auto& dst = impl_->layers[li];
    const auto& src = o.impl_->layers[li];
    auto acc = dst.index->getAccessor();
    for (size_t i = 0; i < src.keys.size(); ++i) {
      if (NonEmpty(src.values[i])) dst.At(acc, src.keys[i]).Merge(src.values[i]);
    }
  }
  auto acc = impl_->evidence.index->getAccessor();
  const auto& se = o.impl_->evidence;
  for (size_t i = 0; i < se.keys.size(); ++i) {
    if (NonEmpty(se.values[i])) impl_->evidence.At(acc, se.keys[i]).Merge(se.values[i]);
  }
  for (const auto& [job, n] : o.provenance_) provenance_[job] += n;
  return Status::Ok();
}

Status Tile::Subtract(const Tile& o) {
  if (o.key_ != key_) return Status::FailedPrecondition("subtracting tiles with different keys");
  if (o.config_.ndt_resolutions != config_.ndt_resolutions) {
    return Status::FailedPrecondition("subtracting tiles with different layer configurations");
  }
  // Check everything first: nothing is changed unless the whole subtraction is valid.
  for (size_t li = 0; li < impl_->layers.size(); ++li) {
    const auto& src = o.impl_->layers[li];
    for (size_t i = 0; i < src.keys.size(); ++i) {
      if (!NonEmpty(src.values[i])) continue;
      const VoxelStats* have = impl_->layers[li].Find(src.keys[i]);
      if (!have || have->count < src.values[i].count) {
        return Status::FailedPrecondition("subtracting more points than a voxel holds");
      }
    }
  }
  const auto& se = o.impl_->evidence;
  for (size_t i = 0; i < se.keys.size(); ++i) {
    if (!NonEmpty(se.values[i])) continue;
    const EvidenceCell* have = impl_->evidence.Find(se.keys[i]);
    if (!have || have->hits < se.values[i].hits || have->misses < se.values[i].misses) {
      return Status::FailedPrecondition("subtracting more evidence than a voxel holds");
    }
  }
  for (const auto& [job, n] : o.provenance_) {
    auto it = provenance_.find(job);
    if (it == provenance_.end() || it->second < n) {
      return Status::FailedPrecondition("subtracting observations of job '" + job + "' the tile does not hold");
    }
  }
  for (size_t li = 0; li < impl_->layers.size(); ++li) {
    auto& dst = impl_->layers[li];
    const auto& src = o.impl_->layers[li];
    auto acc = dst.index->getAccessor();
    for (size_t i = 0; i < src.keys.size(); ++i) {
      if (NonEmpty(src.values[i])) dst.At(acc, src.keys[i]).Subtract(src.values[i]);
    }
  }
  auto acc = impl_->evidence.index->getAccessor();
  for (size_t i = 0; i < se.keys.size(); ++i) {
    if (!NonEmpty(se.values[i])) continue;
    EvidenceCell& c = impl_->evidence.At(acc, se.keys[i]);
    c.hits -= se.values[i].hits;
    c.misses -= se.values[i].misses;
    // last_observed_ns is a max, not a sum: it cannot be undone and is kept.
  }
  for (const auto& [job, n] : o.provenance_) {
    auto it = provenance_.find(job);
    it->second -= n;
    if (it->second == 0) provenance_.erase(it);
  }
  return Status::Ok();
}

std::vector<KeyedStats> Tile::SortedCells(size_t layer) const {
  std::vector<KeyedStats> out;
  if (layer >= impl_->layers.size()) return out;
  const auto& l = impl_->layers[layer];
  for (size_t i = 0; i < l.keys.size(); ++i)
    if (NonEmpty(l.values[i])) out.push_back({l.keys[i], l.values[i]});
  std::sort(out.begin(), out.end(), [](const KeyedStats& a, const KeyedStats& b) { return KeyLess(a.key, b.key); });
  return out;
}

std::vector<KeyedEvidence> Tile::SortedEvidence() const {
  std::vector<KeyedEvidence> out;
  const auto& e = impl_->evidence;
  for (size_t i = 0; i < e.keys.size(); ++i)
    if (NonEmpty(e.values[i])) out.push_back({e.keys[i], e.values[i]});
  std::sort(out.begin(), out.end(),
            [](const KeyedEvidence& a, const KeyedEvidence& b) { return KeyLess(a.key, b.key); });
  return out;
}

size_t Tile::NumCells(size_t layer) const {
  if (layer >= impl_->layers.size()) return 0;
  const auto& v = impl_->layers[layer].values;
  return static_cast<size_t>(std::count_if(v.begin(), v.end(), [](const VoxelStats& s) { return s.count > 0; }));
}

size_t Tile::NumEvidence() const {
  const auto& v = impl_->evidence.values;
  return static_cast<size_t>(std::count_if(v.begin(), v.end(), [](const EvidenceCell& e) { return NonEmpty(e); }));
}

const VoxelStats* Tile::FindStats(size_t layer, const VoxelKey& key) const {
  if (layer >= impl_->layers.size()) return nullptr;
  const VoxelStats* s = impl_->layers[layer].Find(key);
  return s && s->count > 0 ? s : nullptr;
}

const EvidenceCell* Tile::FindEvidence(const VoxelKey& key) const {
  const EvidenceCell* e = impl_->evidence.Find(key);
  return e && NonEmpty(*e) ? e : nullptr;
}

Result<NdtMap> Tile::ToNdtMap(size_t layer, const NdtMapConfig& base) const {
  if (layer >= impl_->layers.size()) return Status::InvalidArgument("no NDT layer " + std::to_string(layer));
  NdtMapConfig c = base;
  c.resolution_m = impl_->layers[layer].res;
  const auto cells = SortedCells(layer);
  return NdtMap::FromStats(cells, c);
}

bool Tile::Equals(const Tile& o) const {
  if (key_ != o.key_ || config_.ndt_resolutions != o.config_.ndt_resolutions || provenance_ != o.provenance_) {
    return false;
  }
  for (size_t li = 0; li < num_layers(); ++li) {
    const auto a = SortedCells(li), b = o.SortedCells(li);
    if (a.size() != b.size()) return false;
    for (size_t i = 0; i < a.size(); ++i)
      if (a[i].key != b[i].key || !(a[i].stats == b[i].stats)) return false;
  }
  const auto a = SortedEvidence(), b = o.SortedEvidence();
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].key != b[i].key || !(a[i].cell == b[i].cell)) return false;
  return true;
}

void InsertIntoTiles(const Points& pts, const std::string& job_id, const TileConfig& config,
                     std::map<TileKey, Tile>* tiles) {
  const TileGrid grid(config.tile_size);
  std::map<TileKey, Points> split;
  for (const auto& p : pts)
    if (p.allFinite()) split[grid.KeyOf(p)].push_back(p);
  for (auto& [k, v] : split) {
    auto it = tiles->find(k);
    if (it == tiles->end()) it = tiles->emplace(k, Tile(k, config)).first;
    it->second.InsertPoints(v, job_id);
  }
}

Result<NdtMap> NdtMapFromTiles(const std::vector<const Tile*>& tiles, size_t layer, const NdtMapConfig& base) {
  std::vector<KeyedStats> all;
  double res = 0.0;
  for (const Tile* t : tiles) {
    if (layer >= t->num_layers()) return Status::InvalidArgument("no NDT layer " + std::to_string(layer));
    res = t->config().ndt_resolutions[layer];
    auto c = t->SortedCells(layer);
    all.insert(all.end(), c.begin(), c.end());
  }
  if (all.empty()) return Status::InvalidArgument("no cells in the given tiles");
  NdtMapConfig c = base;
  c.resolution_m = res;
  return NdtMap::FromStats(all, c);
}

Result<NdtPyramid> NdtPyramidFromTiles(const std::vector<const Tile*>& tiles, const NdtMapConfig& base) {
  if (tiles.empty()) return Status::InvalidArgument("no tiles");
  const auto& res = tiles.front()->config().ndt_resolutions;
  std::vector<size_t> order(res.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return res[a] > res[b]; });
  std::vector<NdtMap> levels;
  levels.reserve(order.size());
  for (size_t layer : order) {
    HDMAP_ASSIGN_OR_RETURN(NdtMap m, NdtMapFromTiles(tiles, layer, base));
    levels.push_back(std::move(m));
  }
  return NdtPyramid(std::move(levels));
}

}  // namespace hdmap::core
