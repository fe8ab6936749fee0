#include "hdmap/core/ndt/ndt_map.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "ndt_map_impl.hpp"

namespace hdmap::core {
namespace {

// Voxel keys are int32 (OpenVDB coordinates); keep well inside that range.
constexpr double kMaxKeyMagnitude = 1.0e9;

bool KeyLess(const VoxelKey& a, const VoxelKey& b) {
  if (a.x() != b.x()) return a.x() < b.x();
  if (a.y() != b.y()) return a.y() < b.y();
  return a.z() < b.z();
}

Status ValidateConfig(const NdtMapConfig& c) {
  if (!(c.resolution_m > 0.0) || !std::isfinite(c.resolution_m)) {
    return Status::InvalidArgument("ndt map: resolution must be a positive finite number");
  }
  if (c.min_points < 3) return Status::InvalidArgument("ndt map: min_points must be >= 3");
  if (!(c.eigenvalue_floor_ratio > 0.0 && c.eigenvalue_floor_ratio <= 1.0)) {
    return Status::InvalidArgument("ndt map: eigenvalue_floor_ratio must be in (0, 1]");
  }
  return Status::Ok();
}

}  // namespace

std::vector<KeyedStats> NdtMap::Accumulate(const Points& points, double resolution) {
  struct Entry {
    VoxelKey key;
    uint32_t index;
  };
  std::vector<Entry> entries;
  entries.reserve(points.size());
  const double inv = 1.0 / resolution;
  for (uint32_t i = 0; i < points.size(); ++i) {
    const Vec3& p = points[i];
    if (!p.allFinite()) continue;
    const Vec3 r = p * inv;
    if (r.cwiseAbs().maxCoeff() > kMaxKeyMagnitude) continue;
    entries.push_back({VoxelKey(static_cast<int>(std::floor(r.x())), static_cast<int>(std::floor(r.y())),
                                static_cast<int>(std::floor(r.z()))),
                       i});
  }
  std::sort(entries.begin(), entries.end(), [](const Entry& a, const Entry& b) {
    if (a.key != b.key) return KeyLess(a.key, b.key);
    return a.index < b.index;
  });
  std::vector<KeyedStats> out;
  for (size_t i = 0; i < entries.size();) {
    KeyedStats ks;
    ks.key = entries[i].key;
    const Vec3 centre = (ks.key.cast<double>() + Vec3::Constant(0.5)) * resolution;
    size_t j = i;
    for (; j < entries.size() && entries[j].key == ks.key; ++j) ks.stats.Add(points[entries[j].index] - centre);
    out.push_back(ks);
    i = j;
  }
  return out;
}

Result<NdtMap> NdtMap::Build(const Points& points, const NdtMapConfig& config) {
  HDMAP_RETURN_IF_ERROR(ValidateConfig(config));
  const auto stats = Accumulate(points, config.resolution_m);
  return FromStats(stats, config);
}

Result<NdtMap> NdtMap::FromStats(std::span<const KeyedStats> stats, const NdtMapConfig& config) {
  HDMAP_RETURN_IF_ERROR(ValidateConfig(config));
  // Merge repeated keys (input may come from several tiles or drives).
  std::vector<KeyedStats> merged(stats.begin(), stats.end());
  std::stable_sort(merged.begin(), merged.end(),
                   [](const KeyedStats& a, const KeyedStats& b) { return KeyLess(a.key, b.key); });
  size_t w = 0;
  for (size_t r = 0; r < merged.size(); ++r) {
    if (w > 0 && merged[w - 1].key == merged[r].key) {
      merged[w - 1].stats.Merge(merged[r].stats);
    } else {
      merged[w++] = merged[r];
    }
  }
  merged.resize(w);

  auto impl = std::make_shared<Impl>();
  impl->config = config;
  impl->inv_res = 1.0 / config.resolution_m;
  impl->index = openvdb::Int32Grid::create(-1);
  auto acc = impl->index->getAccessor();
  Vec3 lo = Vec3::Constant(std::numeric_limits<double>::infinity());
  Vec3 hi = -lo;
  for (const auto& ks : merged) {
    if (ks.stats.count < config.min_points) continue;
    Mat3 cov;
    if (!RegularizedCovariance(ks.stats.Covariance(), config.eigenvalue_floor_ratio, &cov)) continue;
    NdtCell c;
    c.key = ks.key;
    c.mean = (ks.key.cast<double>() + Vec3::Constant(0.5)) * config.resolution_m + ks.stats.Mean();
    c.cov = cov;
    c.inv_cov = cov.inverse();
    c.count = ks.stats.count;
    {
      Eigen::SelfAdjointEigenSolver<Mat3> es(ks.stats.Covariance());
      const double mx = es.eigenvalues().maxCoeff();
      for (int i = 0; i < 3; ++i) {
        if (es.eigenvalues()[i] <= config.thin_ratio * mx) {
          c.constraint += es.eigenvectors().col(i) * es.eigenvectors().col(i).transpose();
        }
      }
    }
    if (!c.mean.allFinite() || !c.inv_cov.allFinite()) continue;
    acc.setValue(openvdb::Coord(ks.key.x(), ks.key.y(), ks.key.z()), static_cast<int32_t>(impl->cells.size()));
    Impl::Hot h;
    for (int i = 0; i < 3; ++i) h.mean[i] = c.mean[i];
    h.icov[0] = c.inv_cov(0, 0);
    h.icov[1] = c.inv_cov(0, 1);
    h.icov[2] = c.inv_cov(0, 2);
    h.icov[3] = c.inv_cov(1, 1);
    h.icov[4] = c.inv_cov(1, 2);
    h.icov[5] = c.inv_cov(2, 2);
    impl->hot.push_back(h);
    lo = lo.cwiseMin(c.mean);
    hi = hi.cwiseMax(c.mean);
    impl->cells.push_back(c);
  }
  if (impl->cells.empty()) {
    return Status::InvalidArgument("ndt map: no voxel has at least min_points (" + std::to_string(config.min_points) +
                                   ") points");
  }
  impl->lo = lo;
  impl->hi = hi;
  return NdtMap(std::move(impl));
}

double NdtMap::resolution() const { return impl_->config.resolution_m; }
const NdtMapConfig& NdtMap::config() const { return impl_->config; }
size_t NdtMap::size() const { return impl_->cells.size(); }
const std::vector<NdtCell>& NdtMap::cells() const { return impl_->cells; }
std::pair<Vec3, Vec3> NdtMap::Bounds() const { return {impl_->lo, impl_->hi}; }

VoxelKey NdtMap::KeyOf(const Vec3& p) const {
  const auto c = impl_->CoordOf(p);
  return {c.x(), c.y(), c.z()};
}

int NdtMap::Find(const Vec3& p) const {
  if (!p.allFinite() || (p * impl_->inv_res).cwiseAbs().maxCoeff() > kMaxKeyMagnitude) return -1;
  return impl_->index->tree().getValue(impl_->CoordOf(p));
}

Result<NdtPyramid> NdtPyramid::Build(const Points& points, std::vector<double> resolutions, const NdtMapConfig& base) {
  if (resolutions.empty()) return Status::InvalidArgument("ndt pyramid: no resolutions");
  std::sort(resolutions.begin(), resolutions.end(), std::greater<>());
  std::vector<NdtMap> levels;
  for (double r : resolutions) {
    NdtMapConfig c = base;
    c.resolution_m = r;
    HDMAP_ASSIGN_OR_RETURN(NdtMap m, NdtMap::Build(points, c));
    levels.push_back(std::move(m));
  }
  return NdtPyramid(std::move(levels));
}

}  // namespace hdmap::core
