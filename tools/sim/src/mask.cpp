// Voxel change mask and its observation counts (mask.hpp).
#include "hdmap/tools/sim/mask.hpp"

#include <algorithm>
#include <cmath>
#include <set>
#include <tuple>

namespace hdmap::tools::sim {
namespace {

using Key = Eigen::Vector3i;

bool KeyLess(const Key& a, const Key& b) { return std::tie(a.x(), a.y(), a.z()) < std::tie(b.x(), b.y(), b.z()); }

Key VoxelOf(const Vec3& p, double res) {
  return Key(static_cast<int>(std::floor(p.x() / res)), static_cast<int>(std::floor(p.y() / res)),
             static_cast<int>(std::floor(p.z() / res)));
}

Aabb BoxAabb(const OrientedBox& b) {
  Aabb a;
  const double c = std::cos(b.yaw), s = std::sin(b.yaw);
  for (int i = 0; i < 8; ++i) {
    const double lx = (i & 1 ? 1 : -1) * b.half.x(), ly = (i & 2 ? 1 : -1) * b.half.y();
    const double lz = (i & 4 ? 1 : -1) * b.half.z();
    a.Extend(Vec3(b.center.x() + c * lx - s * ly, b.center.y() + s * lx + c * ly, b.center.z() + lz));
  }
  return a;
}

// Segment origin + u (hit - origin), u in [0, 1], against a box: the u interval inside.
bool ClipSegment(const Vec3& o, const Vec3& d, const Aabb& box, double* u0, double* u1) {
  double lo = 0.0, hi = 1.0;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(d[i]) < 1e-15) {
      if (o[i] < box.min[i] || o[i] > box.max[i]) return false;
      continue;
    }
    double a = (box.min[i] - o[i]) / d[i], b = (box.max[i] - o[i]) / d[i];
    if (a > b) std::swap(a, b);
    lo = std::max(lo, a);
    hi = std::min(hi, b);
    if (lo > hi) return false;
  }
  *u0 = lo;
  *u1 = hi;
  return true;
}

}  // namespace

std::vector<Eigen::Vector3i> OccupiedVoxels(const World& world, const Aabb& box, double res) {
  const double h = 0.25 * res;
  std::vector<Key> keys;
  std::vector<const Primitive*> prims;
  world.Query(box, &prims);
  std::vector<Vec3> samples;
  const Ground& g = world.ground();
  for (const Primitive* p : prims) {
    samples.clear();
    SampleSurface(*p, h, &samples);
    for (const auto& x : samples) {
      if (!box.Contains(x) || x.z() < g.Height(x.x(), x.y()) - 1e-9) continue;
      if (world.InsideAny(x, p)) continue;
      keys.push_back(VoxelOf(x, res));
    }
  }
  const int nx = std::max(1, static_cast<int>(std::ceil((box.max.x() - box.min.x()) / h)));
  const int ny = std::max(1, static_cast<int>(std::ceil((box.max.y() - box.min.y()) / h)));
  for (int i = 0; i <= nx; ++i) {
    for (int j = 0; j <= ny; ++j) {
      const double x = std::min(box.max.x(), box.min.x() + i * h), y = std::min(box.max.y(), box.min.y() + j * h);
      const Vec3 p(x, y, g.Height(x, y));
      if (p.z() < box.min.z() || p.z() > box.max.z() || world.InsideAny(p, nullptr)) continue;
      keys.push_back(VoxelOf(p, res));
    }
  }
  std::sort(keys.begin(), keys.end(), KeyLess);
  keys.erase(std::unique(keys.begin(), keys.end()), keys.end());
  return keys;
}

ChangeMask ComputeChangeMask(const World& base, const World& changed, const std::vector<ChangeRecord>& changes,
                             double res) {
  ChangeMask mask;
  mask.resolution_m = res;
  std::set<std::tuple<int, int, int>> assigned;
  for (const auto& c : changes) {
    MaskRegion r;
    r.change_id = c.id;
    if (c.has_before && c.has_after && c.type != ChangeType::kMoved) {
      Aabb box = BoxAabb(c.before);
      box.Extend(BoxAabb(c.after));
      r.boxes.push_back(box.Dilated(2.0 * res));
    } else {
      if (c.has_before) r.boxes.push_back(BoxAabb(c.before).Dilated(2.0 * res));
      if (c.has_after) r.boxes.push_back(BoxAabb(c.after).Dilated(2.0 * res));
    }
    for (const Aabb& box : r.boxes) {
      const auto occ_b = OccupiedVoxels(base, box, res);
      const auto occ_c = OccupiedVoxels(changed, box, res);
      std::vector<Key> add, rem;
      std::set_difference(occ_c.begin(), occ_c.end(), occ_b.begin(), occ_b.end(), std::back_inserter(add), KeyLess);
      std::set_difference(occ_b.begin(), occ_b.end(), occ_c.begin(), occ_c.end(), std::back_inserter(rem), KeyLess);
      auto emit = [&](const std::vector<Key>& keys, VoxelChange type, uint32_t* n, Aabb* bounds) {
        for (const auto& k : keys) {
          if (!assigned.insert({k.x(), k.y(), k.z()}).second) continue;
          mask.voxels.push_back(MaskVoxel{k.x(), k.y(), k.z(), type, c.id, 0});
          ++*n;
          bounds->Extend(k.cast<double>() * res);
          bounds->Extend((k.cast<double>() + Vec3::Ones()) * res);
        }
      };
      emit(add, VoxelChange::kAdded, &r.added_voxels, &r.added_bounds);
      emit(rem, VoxelChange::kRemoved, &r.removed_voxels, &r.removed_bounds);
    }
    mask.regions.push_back(r);
  }
  std::stable_sort(mask.voxels.begin(), mask.voxels.end(), [](const MaskVoxel& a, const MaskVoxel& b) {
    return std::tie(a.change_id, a.change, a.ix, a.iy, a.iz) < std::tie(b.change_id, b.change, b.ix, b.iy, b.iz);
  });
  return mask;
}

MaskObserver::MaskObserver(const ChangeMask& mask) : res_(mask.resolution_m) {
  count_size_ = mask.voxels.size();
  counts_ = std::make_unique<std::atomic<uint32_t>[]>(std::max<size_t>(1, count_size_));
  for (size_t i = 0; i < count_size_; ++i) counts_[i].store(0, std::memory_order_relaxed);
  std::vector<std::vector<size_t>> grids_of(mask.regions.size());
  for (size_t r = 0; r < mask.regions.size(); ++r) {
    for (const Aabb& box : mask.regions[r].boxes) {
      Grid g;
      g.box = box;
      g.lo = VoxelOf(box.min, res_);
      const Key hi = VoxelOf(box.max, res_);
      g.dims = (hi - g.lo).array() + 1;
      const size_t n = static_cast<size_t>(g.dims.x()) * g.dims.y() * g.dims.z();
      g.flags.assign(n, 0);
      g.voxel.assign(n, -1);
      grids_of[r].push_back(grids_.size());
      grids_.push_back(std::move(g));
    }
  }
  // A voxel is entered in every box of its change that holds it; the boxes of different changes
  // may overlap, so a voxel lives only in its own change's boxes (never double-counted: one box
  // of a ray's traversal at a time, and boxes of one change are disjoint for a moved object
  // except when its old and new places are close: then it is counted in the first only).
  for (size_t i = 0; i < mask.voxels.size(); ++i) {
    const MaskVoxel& v = mask.voxels[i];
    if (v.change_id >= grids_of.size()) continue;
    for (size_t gi : grids_of[v.change_id]) {
      Grid& g = grids_[gi];
      const Key k = Key(v.ix, v.iy, v.iz) - g.lo;
      if ((k.array() < 0).any() || (k.array() >= g.dims.array()).any()) continue;
      const size_t idx = (static_cast<size_t>(k.z()) * g.dims.y() + k.y()) * g.dims.x() + k.x();
      g.flags[idx] = static_cast<uint8_t>(v.change);
      g.voxel[idx] = static_cast<int32_t>(i);
      break;
    }
  }
}

std::vector<uint32_t> MaskObserver::RegionsNear(const Vec3& p, double range) const {
  std::vector<uint32_t> out;
  for (uint32_t r = 0; r < grids_.size(); ++r) {
    const Vec3 q = p.cwiseMax(grids_[r].box.min).cwiseMin(grids_[r].box.max);
    if ((q - p).norm() <= range) out.push_back(r);
  }
  return out;
}

void MaskObserver::Observe(const Vec3& origin, const Vec3& hit, bool static_hit) {
  std::vector<uint32_t> all(grids_.size());
  for (uint32_t r = 0; r < all.size(); ++r) all[r] = r;
  Observe(origin, hit, static_hit, all);
}

void MaskObserver::Observe(const Vec3& origin, const Vec3& hit, bool static_hit, const std::vector<uint32_t>& regions) {
  const Key hit_key = VoxelOf(hit, res_);
  const Vec3 d = hit - origin;
  for (uint32_t r : regions) {
    const Grid& g = grids_[r];
    auto index = [&](const Key& k, size_t* idx) {
      const Key l = k - g.lo;
      if ((l.array() < 0).any() || (l.array() >= g.dims.array()).any()) return false;
      *idx = (static_cast<size_t>(l.z()) * g.dims.y() + l.y()) * g.dims.x() + l.x();
      return true;
    };
    size_t idx;
    if (static_hit && g.box.Contains(hit) && index(hit_key, &idx) && (g.flags[idx] & 1u)) {
      counts_[g.voxel[idx]].fetch_add(1, std::memory_order_relaxed);
    }
    double u0, u1;
    if (!ClipSegment(origin, d, g.box, &u0, &u1)) continue;
    // 3D DDA over the voxels the segment crosses inside the region, before the return voxel.
    const Vec3 a = origin + u0 * d;
    Key k = VoxelOf(a, res_);
    Key step;
    Vec3 t_max, t_delta;
    const double len = d.norm();
    if (len < 1e-9) continue;
    for (int i = 0; i < 3; ++i) {
      const double di = d[i] / len;
      if (std::abs(di) < 1e-15) {
        step[i] = 0;
        t_max[i] = t_delta[i] = 1e300;
        continue;
      }
      step[i] = di > 0 ? 1 : -1;
      const double boundary = (k[i] + (di > 0 ? 1 : 0)) * res_;
      t_max[i] = u0 * len + (boundary - a[i]) / di;
      t_delta[i] = res_ / std::abs(di);
    }
    const double t_end = u1 * len;
    for (int guard = 0; guard < 100000; ++guard) {
      if (k == hit_key) break;
      if (index(k, &idx) && (g.flags[idx] & 2u)) counts_[g.voxel[idx]].fetch_add(1, std::memory_order_relaxed);
      int axis = 0;
      if (t_max[1] < t_max[axis]) axis = 1;
      if (t_max[2] < t_max[axis]) axis = 2;
      if (t_max[axis] > t_end) break;
      k[axis] += step[axis];
      t_max[axis] += t_delta[axis];
    }
  }
}

void MaskObserver::Finish(ChangeMask* mask) const {
  for (size_t i = 0; i < mask->voxels.size() && i < count_size_; ++i) {
    mask->voxels[i].observations = counts_[i].load(std::memory_order_relaxed);
  }
  CountObserved(mask);
}

void CountObserved(ChangeMask* mask) {
  for (auto& r : mask->regions) r.observed_added = r.observed_removed = 0;
  for (const MaskVoxel& v : mask->voxels) {
    if (v.observations == 0 || v.change_id >= mask->regions.size()) continue;
    MaskRegion& r = mask->regions[v.change_id];
    (v.change == VoxelChange::kAdded ? r.observed_added : r.observed_removed)++;
  }
}

ChangeMask WithKindsSwapped(ChangeMask mask) {
  for (MaskVoxel& v : mask.voxels) {
    v.change = v.change == VoxelChange::kAdded ? VoxelChange::kRemoved : VoxelChange::kAdded;
  }
  return mask;
}

}  // namespace hdmap::tools::sim
