/// @file voxel_filter.hpp
/// @brief Voxel-grid downsampling: one centroid per occupied voxel.
///
/// Equivalent to pcl::VoxelGrid's centroid mode. Deterministic: output sorted by voxel key.
/// Non-finite input points are dropped. Voxels are anchored at `origin` (default the frame origin);
/// centroids are accumulated relative to each voxel's corner, so UTM-scale input keeps precision.
#pragma once

#include "hdmap/core/geometry/pose.hpp"

namespace hdmap::core {

/// Returns one centroid per voxel of edge `leaf` (m, > 0). Empty input gives empty output.
Points VoxelDownsample(const Points& points, double leaf, const Vec3& origin = Vec3::Zero());

}  // namespace hdmap::core
