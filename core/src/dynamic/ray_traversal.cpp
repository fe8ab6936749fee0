#include "hdmap/core/dynamic/ray_traversal.hpp"

#include <algorithm>

namespace hdmap::core {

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
  const double res = config.resolution;
  if (!origin.allFinite() || !(res > 0.0) || !std::isfinite(res) || !(config.max_range > 0.0)) return;
  if ((origin / res).cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) return;
  if (map_points.size() >= (size_t{1} << 31)) return;  // indices are packed in 31 bits
  // Sort compact (key, point) records, then gather each key's points.
  using Entry = std::array<int32_t, 4>;  // key x y z, point index << 1 | truncated (as bits)
  std::vector<Entry>& entries = scratch->entries;
  entries.clear();
  entries.reserve(map_points.size());
  auto it_of = [](const Entry& e) { return static_cast<uint32_t>(e[3]); };
  const double min_sq = config.min_range * config.min_range;
  const double max_sq = config.max_range * config.max_range;
  auto end_point = [&](uint32_t i, bool truncated) -> Vec3 {
    const Vec3& p = map_points[i];
    if (!truncated) return p;
    const Vec3 d = p - origin;
    return origin + d * (config.max_range / d.norm());
  };
  for (uint32_t i = 0; i < map_points.size(); ++i) {
    const Vec3& p = map_points[i];
    if (!p.allFinite()) continue;
    const double r2 = (p - origin).squaredNorm();
    if (r2 < min_sq || r2 == 0.0) continue;
    const bool truncated = r2 > max_sq;
    const Vec3 e = end_point(i, truncated);
    if ((e / res).cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) continue;
    const VoxelKey k = KeyOfPoint(e, res);
    entries.push_back({k.x(), k.y(), k.z(), static_cast<int32_t>((i << 1) | (truncated ? 1u : 0u))});
  }
  std::sort(entries.begin(), entries.end(), [&](const Entry& a, const Entry& b) {
    if (a[0] != b[0]) return a[0] < b[0];
    if (a[1] != b[1]) return a[1] < b[1];
    if (a[2] != b[2]) return a[2] < b[2];
    // Same voxel: points before truncated ones, then by index.
    if ((it_of(a) & 1u) != (it_of(b) & 1u)) return (it_of(a) & 1u) < (it_of(b) & 1u);
    return it_of(a) < it_of(b);
  });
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
