#include "hdmap/core/geometry/voxel_filter.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>

namespace hdmap::core {

Points VoxelDownsample(const Points& points, double leaf, const Vec3& origin) {
  if (!(leaf > 0.0)) return {};
  struct Entry {
    std::array<int64_t, 3> key;
    uint32_t index;
  };
  std::vector<Entry> entries;
  entries.reserve(points.size());
  const double inv = 1.0 / leaf;
  for (uint32_t i = 0; i < points.size(); ++i) {
    const Vec3& p = points[i];
    if (!p.allFinite()) continue;
    const Vec3 r = (p - origin) * inv;
    entries.push_back({{static_cast<int64_t>(std::floor(r.x())), static_cast<int64_t>(std::floor(r.y())),
                        static_cast<int64_t>(std::floor(r.z()))},
                       i});
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    return a.key != b.key ? a.key < b.key : a.index < b.index;
  });
  Points out;
  for (size_t i = 0; i < entries.size();) {
    size_t j = i;
    const Vec3 corner = origin + Vec3(static_cast<double>(entries[i].key[0]), static_cast<double>(entries[i].key[1]),
                                      static_cast<double>(entries[i].key[2])) *
                                     leaf;
    Vec3 sum = Vec3::Zero();
    for (; j < entries.size() && entries[j].key == entries[i].key; ++j) sum += points[entries[j].index] - corner;
    out.push_back(corner + sum / static_cast<double>(j - i));
    i = j;
  }
  return out;
}

}  // namespace hdmap::core
