# hdmap-bench: benchmarks measured side by side with their baselines (docs/benchmarks.md).
if(HDMAP_BUILD_BENCH)
  hdmap_add_executable(hdmap-bench
    SOURCES bench_main.cpp ndt_bench.cpp
    DEPS hdmap::core hdmap::cloud_io hdmap::pcl CLI11::CLI11 nlohmann_json::nlohmann_json TBB::tbb)
endif()
