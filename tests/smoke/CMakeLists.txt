hdmap_add_test(stack_smoke_test
  SOURCES stack_smoke_test.cpp
  DEPS hdmap::server hdmap::client OpenVDB::openvdb draco::draco GeographicLib::GeographicLib hdmap::pcl
  LABELS unit)
