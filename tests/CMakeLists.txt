# Tests: one gtest executable per module area, labelled unit / integration / e2e.
hdmap_add_test(stack_smoke_test
  SOURCES smoke/stack_smoke_test.cpp
  DEPS hdmap::server hdmap::client OpenVDB::openvdb draco::draco GeographicLib::GeographicLib hdmap::pcl
  LABELS unit)

hdmap_add_test(layering_test SOURCES layering/layering_test.cpp LABELS unit)

hdmap_add_test(ndt_test
  SOURCES core/ndt_test.cpp core/voxel_stats_test.cpp
  DEPS hdmap::core hdmap::cloud_io TBB::tbb
  LABELS unit)
