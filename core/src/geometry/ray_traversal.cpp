#include "hdmap/core/geometry/ray_traversal.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cstdint>

#include "hdmap/core/geometry/voxel_filter.hpp"

namespace hdmap::core {

namespace {

using Entry = std::array<int32_t, 4>;  // key x y z, point index << 1 | truncated (as bits)

// Sorts entries by (x, y, z, truncated, index). The keys of one scan span a few hundred voxels per
// axis, so (key − smallest key, truncated) packs into one 64-bit integer, radix sorted
// (StableRadixSort); the sort is stable and the entries arrive in index order, so the result is
// exactly the comparison sort's. The comparison sort of these entries was a third of the dynamic
// and change stages' time (perf, pipeline bench seed 3). Wider spans take the comparison sort.
void SortEntries(std::vector<Entry>* entries_in, RayScratch* scratch) {
  std::vector<Entry>& entries = *entries_in;
  auto it_of = [](const Entry& e) { return static_cast<uint32_t>(e[3]); };
  if (entries.size() < 2) return;
  Entry lo = entries[0], hi = entries[0];
  for (const Entry& e : entries) {
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], e[a]), hi[a] = std::max(hi[a], e[a]);
  }
  size_t bits[3];
  for (int a = 0; a < 3; ++a) bits[a] = std::bit_width(static_cast<uint64_t>(int64_t{hi[a]} - int64_t{lo[a]}));
  if (bits[0] + bits[1] + bits[2] + 1 > 64) {
    std::sort(entries.begin(), entries.end(), [&](const Entry& a, const Entry& b) {
      if (a[0] != b[0]) return a[0] < b[0];
      if (a[1] != b[1]) return a[1] < b[1];
      if (a[2] != b[2]) return a[2] < b[2];
      if ((it_of(a) & 1u) != (it_of(b) & 1u)) return (it_of(a) & 1u) < (it_of(b) & 1u);
      return it_of(a) < it_of(b);
    });
    return;
  }
  std::vector<uint64_t>& packed = scratch->packed;
  std::vector<uint64_t>& packed_tmp = scratch->packed_tmp;
  std::vector<uint32_t>& order = scratch->order;
  std::vector<uint32_t>& order_tmp = scratch->order_tmp;
  packed.resize(entries.size());
  order.resize(entries.size());
  for (size_t i = 0; i < entries.size(); ++i) {
    const Entry& e = entries[i];
    uint64_t v = static_cast<uint64_t>(int64_t{e[0]} - int64_t{lo[0]});
    v = (v << bits[1]) | static_cast<uint64_t>(int64_t{e[1]} - int64_t{lo[1]});
    v = (v << bits[2]) | static_cast<uint64_t>(int64_t{e[2]} - int64_t{lo[2]});
    v = (v << 1) | (it_of(e) & 1u);
    packed[i] = v;
    order[i] = static_cast<uint32_t>(i);
  }
  StableRadixSort(&packed, &order, &packed_tmp, &order_tmp);
  std::vector<Entry>& sorted = scratch->sorted;
  sorted.resize(entries.size());
  for (size_t i = 0; i < order.size(); ++i) sorted[i] = entries[order[i]];
  entries.swap(sorted);
}

}  // namespace

std::vector<ScanRay> DownsampleRays(const Points& map_points, const Vec3& origin, const RaySamplingConfig& config) {
  std::vector<ScanRay> out;
  RayScratch scratch;
  DownsampleRays(map_points, origin, config, &out, &scratch);
  return out;
}

void DownsampleRays(const Points& map_points, const Vec3& origin, const RaySamplingConfig& config,
                    std::vector<ScanRay>* out_rays, RayScratch* scratch) {
  std::vector<ScanRay>& out = *out_rays;
  out.clear();
  const double res = config.resolution_m;
  if (!origin.allFinite() || !(res > 0.0) || !std::isfinite(res) || !(config.max_range_m > 0.0)) return;
  if ((origin / res).cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) return;
  if (map_points.size() >= (size_t{1} << 31)) return;  // indices are packed in 31 bits
  // Sort compact (key, point) records, then gather each key's points.
  std::vector<Entry>& entries = scratch->entries;
  entries.clear();
  entries.reserve(map_points.size());
  auto it_of = [](const Entry& e) { return static_cast<uint32_t>(e[3]); };
  const double min_sq = config.min_range_m * config.min_range_m;
  const double max_sq = config.max_range_m * config.max_range_m;
  auto end_point = [&](uint32_t i, bool truncated) -> Vec3 {
    const Vec3& p = map_points[i];
    if (!truncated) return p;
    const Vec3 d = p - origin;
    return origin + d * (config.max_range_m / d.norm());
  };
  for (uint32_t i = 0; i < map_points.size(); ++i) {
    const Vec3& p = map_points[i];
    if (!p.allFinite()) continue;
    const double r2 = (p - origin).squaredNorm();
    if (r2 < min_sq || r2 == 0.0) continue;
    const bool truncated = r2 > max_sq;
    const Vec3 e = end_point(i, truncated);
    VoxelKey k;
    if (!CheckedKeyOfPoint(e, res, &k)) continue;
    entries.push_back({k.x(), k.y(), k.z(), static_cast<int32_t>((i << 1) | (truncated ? 1u : 0u))});
  }
  SortEntries(&entries, scratch);
  auto same_group = [&](const Entry& a, const Entry& b) {
    return a[0] == b[0] && a[1] == b[1] && a[2] == b[2] && (it_of(a) & 1u) == (it_of(b) & 1u);
  };
  size_t groups = 0;
  for (size_t i = 0; i < entries.size(); ++i) groups += i == 0 || !same_group(entries[i], entries[i - 1]);
  out.reserve(groups);
  for (size_t i = 0; i < entries.size();) {
    const VoxelKey key(entries[i][0], entries[i][1], entries[i][2]);
    const bool truncated = (it_of(entries[i]) & 1u) != 0;
    const Vec3 centre = VoxelCentre(key, res);
    ScanRay r;
    size_t j = i;
    for (; j < entries.size() && same_group(entries[j], entries[i]); ++j) {
      r.stats.Add(end_point(it_of(entries[j]) >> 1, truncated) - centre);
    }
    r.points = static_cast<uint32_t>(j - i);
    r.target = centre + r.stats.Mean();
    r.end_key = key;
    r.truncated = truncated;
    r.length = (r.target - origin).norm();
    out.push_back(r);
    i = j;
  }
}

}  // namespace hdmap::core
