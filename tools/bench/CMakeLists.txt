# hdmap-bench: benchmarks measured side by side with their baselines (docs/benchmarks.md).
if(HDMAP_BUILD_BENCH)
  hdmap_add_executable(hdmap-bench
    SOURCES bench_main.cpp ndt_bench.cpp logio_bench.cpp codec_bench.cpp layout_bench.cpp service_bench.cpp
            store_bench.cpp
    DEPS hdmap::core hdmap::cloud_io hdmap::pcl CLI11::CLI11 nlohmann_json::nlohmann_json TBB::tbb hdmap::logio hdmap::codec OpenVDB::openvdb hdmap::mapdir
         hdmap::server hdmap::client hdmap::proto hdmap::storage hdmap::digest)
  target_compile_definitions(hdmap-bench PRIVATE HDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  # The pipeline benchmark is its own executable without PCL (pipeline_bench.cpp says why);
  # `hdmap-bench pipeline` runs it.
  hdmap_add_executable(hdmap-bench-pipeline
    SOURCES pipeline_bench.cpp
    DEPS hdmap::workers hdmap::sim hdmap::import hdmap::storage hdmap::logio hdmap::geo CLI11::CLI11
         nlohmann_json::nlohmann_json)
  # `hdmap-bench workers` (jobs per hour with 1 or 2 hdmap-worker processes) runs it.
  hdmap_add_executable(hdmap-bench-workers
    SOURCES workers_bench.cpp
    DEPS hdmap::sim hdmap::import hdmap::storage CLI11::CLI11 nlohmann_json::nlohmann_json)
  # `hdmap-bench codec` builds its simulated map with the sibling hdmapctl (sim + map build).
  add_dependencies(hdmap-bench hdmap-bench-pipeline hdmap-bench-workers hdmapctl hdmap-worker)
endif()
# GCC 12 reports -Warray-bounds inside Eigen's SSE code as inlined into PCL's registration
# templates (xmmintrin.h, a system header; a known false positive). Not in project code.
set_source_files_properties(ndt_bench.cpp codec_bench.cpp PROPERTIES COMPILE_OPTIONS "-Wno-array-bounds")
