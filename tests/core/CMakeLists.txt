hdmap_add_test(ndt_test
  SOURCES ndt_test.cpp voxel_stats_test.cpp ndt_real_test.cpp tile_test.cpp
  DEPS hdmap::core hdmap::cloud_io TBB::tbb
  LABELS unit)

# Dynamic removal (core/dynamic) and change detection (core/change) on synthetic scenes from
# synthetic_lidar.hpp (docs/change.md).
hdmap_add_test(change_test
  SOURCES dynamic_filter_test.cpp change_detector_test.cpp change_regions_test.cpp
  DEPS hdmap::core
  LABELS unit)

# Frame registration (core/registration), the tile cell algebra (core/tile/tile_cells.hpp) and the
# map builder's evidence rule (core/tile/frame_evidence.hpp).
hdmap_add_test(registration_test
  SOURCES frame_registrar_test.cpp tile_cells_test.cpp frame_evidence_test.cpp
  DEPS hdmap::core
  LABELS unit)
