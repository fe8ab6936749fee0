# workers/: the processing pipeline (register -> dynamic removal -> change mask -> tile update).
# hdmap_workers may link storage, codec and core only (docs/architecture.md).
hdmap_add_library(hdmap_workers
  SOURCES src/pipeline.cpp src/tile_cache.cpp src/region_codec.cpp src/worker.cpp
  PUBLIC_DEPS hdmap::core hdmap::geo hdmap::storage hdmap::logio hdmap::proto
  PRIVATE_DEPS hdmap::codec TBB::tbb)
