// Internal: the OpenVDB-backed state of an NdtMap. Only core/src includes this (OpenVDB is heavy).
#pragma once

#include <openvdb/openvdb.h>

#include <cmath>

#include "hdmap/core/ndt/ndt_map.hpp"

namespace hdmap::core {

struct NdtMap::Impl {
  NdtMapConfig config;
  double inv_res = 1.0;
  std::vector<NdtCell> cells;
  /// Hot-loop copy of each cell: mean and the upper triangle of the inverse covariance.
  struct Hot {
    double mean[3];
    double icov[6];  // xx xy xz yy yz zz
  };
  std::vector<Hot> hot;
  openvdb::Int32Grid::Ptr index;  // voxel key -> index into cells/hot; background -1
  Vec3 lo = Vec3::Zero(), hi = Vec3::Zero();

  openvdb::Coord CoordOf(const Vec3& p) const {
    return openvdb::Coord(static_cast<int32_t>(std::floor(p.x() * inv_res)),
                          static_cast<int32_t>(std::floor(p.y() * inv_res)),
                          static_cast<int32_t>(std::floor(p.z() * inv_res)));
  }
};

}  // namespace hdmap::core
