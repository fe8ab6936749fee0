# hdmap_core: the algorithms (geometry, NDT, change, dynamic, geo). No I/O, no RPC, no PCL.
# Allowed dependencies (docs/architecture.md): Eigen, TBB, OpenVDB, GeographicLib.
hdmap_add_library(hdmap_core
  SOURCES
    src/status.cpp
    src/voxel_filter.cpp
    src/ndt/ndt_map.cpp
    src/ndt/ndt_matcher.cpp
  PUBLIC_DEPS Eigen3::Eigen
  PRIVATE_DEPS OpenVDB::openvdb TBB::tbb GeographicLib::GeographicLib)
