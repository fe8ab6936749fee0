#include "hdmap/core/tile/frame_evidence.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

namespace hdmap::core {

Status FrameEvidence::Validate(const FrameEvidenceConfig& c) {
  if (!(c.resolution_m > 0) || !std::isfinite(c.resolution_m)) {
    return Status::InvalidArgument("evidence resolution must be > 0");
  }
  if (!(c.min_range_m >= 0) || !std::isfinite(c.min_range_m)) {
    return Status::InvalidArgument("evidence min range must be >= 0");
  }
  if (!(c.max_range_m > 0) || !std::isfinite(c.max_range_m)) {
    return Status::InvalidArgument("evidence max range must be > 0");
  }
  if (c.max_range_m > 300.0 * c.resolution_m) {
    return Status::InvalidArgument("evidence max range must be at most 300 evidence cells (150 m at 0.5 m)");
  }
  if (c.skip_cells < 0 || c.skip_cells > 1000)
    return Status::InvalidArgument("evidence skip cells must be in [0, 1000]");
  if (c.hit_clearance_cells < 0 || c.hit_clearance_cells > 3) {
    return Status::InvalidArgument("evidence hit clearance must be in [0, 3] cells");
  }
  return Status::Ok();
}

Result<FrameEvidence> FrameEvidence::Create(const FrameEvidenceConfig& c) {
  HDMAP_RETURN_IF_ERROR(Validate(c));
  return FrameEvidence(c);
}

FrameEvidence::FrameEvidence(const FrameEvidenceConfig& config) : config_(config) {
  half_ = static_cast<int64_t>(std::ceil(config_.max_range_m / config_.resolution_m)) + 2;
  const int64_t side = 2 * half_ + 1;
  const size_t words = static_cast<size_t>((side * side * side + 63) / 64);
  hit_bits_.assign(words, 0);
  miss_bits_.assign(words, 0);
}

Result<FrameObservations> FrameEvidence::Observe(const Points& map_points, const Vec3& origin, int64_t stamp_ns) {
  const double res = config_.resolution_m;
  if (!origin.allFinite() || (origin / res).cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude / 2) {
    return Status::InvalidArgument("sensor position out of range");
  }
  // Bit index of a cell in the cube around the sensor's cell (-1 outside). Both bit sets are
  // all clear between calls.
  const VoxelKey o = KeyOfPoint(origin, res);
  const int64_t h = half_, side = 2 * h + 1;
  auto bit = [&](const VoxelKey& k) -> int64_t {
    const int64_t dx = int64_t{k.x()} - o.x(), dy = int64_t{k.y()} - o.y(), dz = int64_t{k.z()} - o.z();
    if (std::abs(dx) > h || std::abs(dy) > h || std::abs(dz) > h) return -1;
    return ((dx + h) * side + (dy + h)) * side + (dz + h);
  };
  auto test = [](const std::vector<uint64_t>& b, int64_t i) {
    return (b[static_cast<size_t>(i) >> 6] >> (i & 63)) & 1u;
  };
  auto set = [](std::vector<uint64_t>& b, int64_t i) { b[static_cast<size_t>(i) >> 6] |= uint64_t{1} << (i & 63); };
  auto clear = [](std::vector<uint64_t>& b, int64_t i) {
    b[static_cast<size_t>(i) >> 6] &= ~(uint64_t{1} << (i & 63));
  };

  // Hits: the cells holding the frame's points (once per frame).
  hit_keys_.clear();
  for (const Vec3& p : map_points) {
    if (!p.allFinite() || (p / res).cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) continue;
    hit_keys_.push_back(KeyOfPoint(p, res));
  }
  std::sort(hit_keys_.begin(), hit_keys_.end(), VoxelKeyLess);
  hit_keys_.erase(std::unique(hit_keys_.begin(), hit_keys_.end()), hit_keys_.end());
  const int cl = config_.hit_clearance_cells;
  auto for_near = [&](const VoxelKey& k, auto&& fn) {
    for (int dx = -cl; dx <= cl; ++dx)
      for (int dy = -cl; dy <= cl; ++dy)
        for (int dz = -cl; dz <= cl; ++dz) {
          if (const int64_t i = bit(k + VoxelKey(dx, dy, dz)); i >= 0) fn(i);
        }
  };
  for (const auto& k : hit_keys_) for_near(k, [&](int64_t i) { set(hit_bits_, i); });
  // Misses: cells the frame's rays passed through before their last skip + 1 cells, once per
  // frame, not where the frame hit.
  DownsampleRays(map_points, origin, {res, config_.min_range_m, config_.max_range_m}, &rays_, &ray_scratch_);
  miss_keys_.clear();
  const size_t skip = static_cast<size_t>(config_.skip_cells) + 1;
  for (const ScanRay& ray : rays_) {
    ray_cells_.clear();
    TraverseVoxels(origin, ray.target, res, [&](const VoxelKey& k, double, double) {
      ray_cells_.push_back(k);
      return true;
    });
    const size_t n = ray.truncated ? ray_cells_.size() : (ray_cells_.size() > skip ? ray_cells_.size() - skip : 0);
    for (size_t c = 0; c < n; ++c) {
      const int64_t i = bit(ray_cells_[c]);
      if (i < 0 || test(hit_bits_, i) || test(miss_bits_, i)) continue;
      set(miss_bits_, i);
      miss_keys_.push_back(ray_cells_[c]);
    }
  }
  FrameObservations out;
  out.rays = rays_.size();
  out.hits = hit_keys_.size();
  out.cells.reserve(hit_keys_.size() + miss_keys_.size());
  for (const auto& k : hit_keys_) {
    for_near(k, [&](int64_t i) { clear(hit_bits_, i); });
    out.cells.push_back({k, EvidenceCell{1, 0, stamp_ns}});
  }
  for (const auto& k : miss_keys_) {
    clear(miss_bits_, bit(k));
    out.cells.push_back({k, EvidenceCell{0, 1, stamp_ns}});
  }
  return out;
}

}  // namespace hdmap::core
