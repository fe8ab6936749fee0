#include "hdmap/core/geometry/voxel_filter.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

namespace hdmap::core {
namespace {

using Key = std::array<int64_t, 3>;

// One centroid per run of equal keys in `order` (indices into points, grouped by key, each run in
// ascending index order). Sums relative to the voxel's corner, so UTM-scale input keeps precision.
// The sums are taken in one pass over the points in input order, each point added to its voxel's
// sum: per voxel the same additions in the same (ascending index) order as walking the runs, so
// the same bits, but the points are read sequentially. Gathering them in key order was a cache
// miss per point and most of this function's time (perf, pipeline bench).
// `key_of(i)`: the key at sorted position i; `same(i, j)`: positions i and j hold the same key.
template <typename KeyOf, typename Same>
Points Centroids(const Points& points, const std::vector<uint32_t>& order, double leaf, const Vec3& origin,
                 const KeyOf& key_of, const Same& same) {
  constexpr uint32_t kNone = UINT32_MAX;
  thread_local std::vector<uint32_t> group_of, count;
  thread_local Points sum;
  group_of.assign(points.size(), kNone);
  count.clear();
  Points out;  // the voxels' corners first, then the centroids
  size_t groups = 0;
  for (size_t i = 0; i < order.size(); ++i) groups += i == 0 || !same(i, i - 1);
  out.reserve(groups);
  for (size_t i = 0; i < order.size();) {
    const Key k = key_of(i);
    const auto g = static_cast<uint32_t>(out.size());
    out.push_back(origin +
                  Vec3(static_cast<double>(k[0]), static_cast<double>(k[1]), static_cast<double>(k[2])) * leaf);
    size_t j = i;
    for (; j < order.size() && same(j, i); ++j) group_of[order[j]] = g;
    count.push_back(static_cast<uint32_t>(j - i));
    i = j;
  }
  sum.assign(out.size(), Vec3::Zero());
  for (size_t p = 0; p < points.size(); ++p) {
    const uint32_t g = group_of[p];
    if (g != kNone) sum[g] += points[p] - out[g];
  }
  for (size_t g = 0; g < out.size(); ++g) out[g] += sum[g] / static_cast<double>(count[g]);
  return out;
}

}  // namespace

// Keys are packed into one 64-bit integer relative to the cloud's smallest key (21 bits per
// axis: 2,097,152 voxels of span, 210 km at 0.1 m) and sorted with an LSD radix sort, which is
// stable, so each voxel's points keep ascending index order and the output (sorted by key, x
// first) is exactly what a comparison sort by (key, index) gives. Wider clouds take that
// comparison sort. Measured on 64-beam scans: the comparison sort of 3×int64 keys was a quarter
// of the worker pipeline's time.
Points VoxelDownsample(const Points& points, double leaf, const Vec3& origin) {
  if (!(leaf > 0.0)) return {};
  const double inv = 1.0 / leaf;
  // Pass 1: the key range (floor is monotonic: the smallest key is the floor of the smallest
  // coordinate), so keys can be packed as they are computed.
  Vec3 rmin = Vec3::Constant(std::numeric_limits<double>::infinity()), rmax = -rmin;
  size_t finite = 0;
  for (const Vec3& p : points) {
    if (!p.allFinite()) continue;
    const Vec3 r = (p - origin) * inv;
    rmin = rmin.cwiseMin(r);
    rmax = rmax.cwiseMax(r);
    ++finite;
  }
  if (finite == 0) return {};
  auto key_of = [&](const Vec3& p) {
    const Vec3 r = (p - origin) * inv;
    return Key{FloorTo<int64_t>(r.x()), FloorTo<int64_t>(r.y()), FloorTo<int64_t>(r.z())};
  };
  constexpr int kBits = 21;
  constexpr double kSpan = static_cast<double>(int64_t{1} << kBits);
  const Key lo{static_cast<int64_t>(std::floor(rmin.x())), static_cast<int64_t>(std::floor(rmin.y())),
               static_cast<int64_t>(std::floor(rmin.z()))};
  bool packable = true;
  for (int a = 0; a < 3; ++a) packable = packable && std::floor(rmax[a]) - std::floor(rmin[a]) < kSpan - 1;
  if (!packable) {
    std::vector<Key> keys;
    std::vector<uint32_t> order;
    keys.reserve(finite);
    order.reserve(finite);
    for (uint32_t i = 0; i < points.size(); ++i) {
      if (!points[i].allFinite()) continue;
      keys.push_back(key_of(points[i]));
      order.push_back(i);
    }
    std::vector<uint32_t> by_key(keys.size());
    for (uint32_t i = 0; i < by_key.size(); ++i) by_key[i] = i;
    std::sort(by_key.begin(), by_key.end(),
              [&](uint32_t a, uint32_t b) { return keys[a] != keys[b] ? keys[a] < keys[b] : a < b; });
    std::vector<uint32_t> src(by_key.size());
    for (size_t i = 0; i < by_key.size(); ++i) src[i] = order[by_key[i]];
    return Centroids(
        points, src, leaf, origin, [&](size_t i) { return keys[by_key[i]]; },
        [&](size_t i, size_t j) { return keys[by_key[i]] == keys[by_key[j]]; });
  }
  // Scratch kept per thread: fresh multi-megabyte buffers per scan cost more in page faults than
  // the sort itself.
  thread_local std::vector<uint64_t> packed, pk2;
  thread_local std::vector<uint32_t> index, ix2;
  packed.clear();
  index.clear();
  // Each axis takes only the bits its span needs (a scan: ~9 + 9 + 5), so the radix sort runs
  // over 2–3 digits rather than 6.
  const int by = std::bit_width(static_cast<uint64_t>(std::floor(rmax.y()) - std::floor(rmin.y())));
  const int bz = std::bit_width(static_cast<uint64_t>(std::floor(rmax.z()) - std::floor(rmin.z())));
  for (uint32_t i = 0; i < points.size(); ++i) {
    if (!points[i].allFinite()) continue;
    const Key k = key_of(points[i]);
    const uint64_t v = (static_cast<uint64_t>(k[0] - lo[0]) << (by + bz)) |
                       (static_cast<uint64_t>(k[1] - lo[1]) << bz) | static_cast<uint64_t>(k[2] - lo[2]);
    packed.push_back(v);
    index.push_back(i);
  }
  StableRadixSort(&packed, &index, &pk2, &ix2);
  auto unpack = [&](size_t i) {
    const uint64_t v = packed[i];
    return Key{static_cast<int64_t>(v >> (by + bz)) + lo[0],
               static_cast<int64_t>((v >> bz) & ((uint64_t{1} << by) - 1)) + lo[1],
               static_cast<int64_t>(v & ((uint64_t{1} << bz) - 1)) + lo[2]};
  };
  return Centroids(points, index, leaf, origin, unpack, [&](size_t i, size_t j) { return packed[i] == packed[j]; });
}

void StableRadixSort(std::vector<uint64_t>* keys_in, std::vector<uint32_t>* values_in, std::vector<uint64_t>* key_tmp,
                     std::vector<uint32_t>* value_tmp) {
  std::vector<uint64_t>& keys = *keys_in;
  std::vector<uint32_t>& values = *values_in;
  uint64_t max_key = 0;
  for (uint64_t v : keys) max_key = std::max(max_key, v);
  constexpr int kDigit = 11;
  constexpr size_t kBuckets = size_t{1} << kDigit;
  key_tmp->resize(keys.size());
  value_tmp->resize(values.size());
  std::array<size_t, kBuckets> count;
  for (int shift = 0; shift < 64 && (max_key >> shift) != 0; shift += kDigit) {
    count.fill(0);
    for (uint64_t v : keys) ++count[(v >> shift) & (kBuckets - 1)];
    size_t sum = 0;
    for (size_t& c : count) {
      const size_t n = c;
      c = sum;
      sum += n;
    }
    for (size_t i = 0; i < keys.size(); ++i) {
      const size_t d = count[(keys[i] >> shift) & (kBuckets - 1)]++;
      (*key_tmp)[d] = keys[i];
      (*value_tmp)[d] = values[i];
    }
    keys.swap(*key_tmp);
    values.swap(*value_tmp);
  }
}

}  // namespace hdmap::core
