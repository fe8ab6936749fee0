# hdmap_cloud_io: PCD/PLY/.bin reading for the CLI, benchmarks and tests (PCL lives here, not in core).
hdmap_add_library(hdmap_cloud_io
  SOURCES src/cloud_io.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS hdmap::pcl)
