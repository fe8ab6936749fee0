/// @file voxel_filter.hpp
/// @brief Voxel-grid downsampling: one centroid per occupied voxel.
///
/// Equivalent to pcl::VoxelGrid's centroid mode. Deterministic: output sorted by voxel key.
/// Non-finite input points are dropped. Voxels are anchored at `origin` (default the frame origin);
/// centroids are accumulated relative to each voxel's corner, so UTM-scale input keeps precision.
#pragma once

#include <cstdint>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"

namespace hdmap::core {

/// floor(v) as the integer type Int, for v within Int's range: truncation, one lower for negative
/// non-integers (exactly std::floor's value, in a few instructions where baseline x86-64 has no
/// rounding instruction). The voxel keys of every module are computed with it.
template <typename Int>
inline Int FloorTo(double v) {
  const Int i = static_cast<Int>(v);
  return i - (static_cast<double>(i) > v ? 1 : 0);
}

/// Returns one centroid per voxel of edge `leaf` (m, > 0). Empty input gives empty output.
Points VoxelDownsample(const Points& points, double leaf, const Vec3& origin = Vec3::Zero());

/// Sorts the pairs (keys[i], values[i]) by key, stably (equal keys keep their order): an LSD radix
/// sort of 11-bit digits over the digits the largest key uses. For packed voxel keys, several times
/// faster than a comparison sort. `key_tmp` and `value_tmp` are scratch (resized; keep them
/// across calls to save the allocations). keys and values must have the same size.
void StableRadixSort(std::vector<uint64_t>* keys, std::vector<uint32_t>* values, std::vector<uint64_t>* key_tmp,
                     std::vector<uint32_t>* value_tmp);

}  // namespace hdmap::core
