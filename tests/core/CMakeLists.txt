hdmap_add_test(ndt_test
  SOURCES ndt_test.cpp voxel_stats_test.cpp ndt_real_test.cpp tile_test.cpp
  DEPS hdmap::core hdmap::cloud_io TBB::tbb
  LABELS unit)
