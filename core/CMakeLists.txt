# hdmap_core: the algorithms (geometry, NDT, tiles, change, dynamic). No I/O, no RPC, no PCL.
# Allowed dependencies (docs/architecture.md): Eigen, TBB, OpenVDB, GeographicLib.
hdmap_add_library(hdmap_core
  SOURCES
    src/status.cpp
    src/voxel_filter.cpp
    src/motion.cpp
    src/registration/frame_registrar.cpp
    src/tile/tile_cells.cpp
    src/tile/frame_evidence.cpp
    src/ndt/ndt_map.cpp
    src/ndt/ndt_matcher.cpp
    src/tile/tile.cpp
    src/geometry/ray_traversal.cpp
    src/dynamic/dynamic_accumulator.cpp
    src/change/change_accumulator.cpp
    src/change/change_regions.cpp
  PUBLIC_DEPS Eigen3::Eigen
  PRIVATE_DEPS OpenVDB::openvdb TBB::tbb)

# core/geo: hdmap_geo, map frames and geo-referencing (GeographicLib only).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/geo/CMakeLists.txt)
  add_subdirectory(geo)
endif()
