hdmap_add_test(tile_codec_test
  SOURCES tile_codec_test.cpp tile_fuzz_target.cpp
  DEPS hdmap::codec hdmap::core
  LABELS unit)

# libFuzzer target (clang, -DHDMAP_FUZZ=ON): tools/fuzz.sh builds and runs it.
if(HDMAP_FUZZ)
  add_executable(tile_fuzz tile_fuzz_target.cpp)
  target_link_libraries(tile_fuzz PRIVATE hdmap::codec)
  target_link_options(tile_fuzz PRIVATE -fsanitize=fuzzer)
endif()
