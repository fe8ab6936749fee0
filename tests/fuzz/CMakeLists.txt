# Fuzz targets for the parsers of untrusted bytes (fuzz_targets.hpp; issue 23). fuzz_replay_test
# replays each over its committed corpus (corpus/<target>/) in every build, under ASan in CI; with
# -DHDMAP_FUZZ=ON (clang) each is also a libFuzzer executable <target>_fuzz (tools/fuzz.sh).
# hdmapd's streaming upload validator is compiled in from server/src (it is private to the server).
set(_hdmap_fuzz_sources drive_log_fuzz.cpp upload_stream_fuzz.cpp projector_yaml_fuzz.cpp error_details_fuzz.cpp
    page_token_fuzz.cpp log_repack.cpp ${PROJECT_SOURCE_DIR}/server/src/log_stream_validator.cpp
    ${PROJECT_SOURCE_DIR}/server/src/page_token.cpp)
set(_hdmap_fuzz_deps hdmap::logio hdmap::projector_yaml hdmap::proto hdmap::error_details hdmap::digest
    nlohmann_json::nlohmann_json)
hdmap_add_test(fuzz_replay_test
  SOURCES fuzz_replay_test.cpp ${_hdmap_fuzz_sources}
  DEPS ${_hdmap_fuzz_deps}
  LABELS unit)
target_include_directories(fuzz_replay_test PRIVATE ${PROJECT_SOURCE_DIR}/server/src ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(fuzz_replay_test PRIVATE HDMAP_FUZZ_CORPUS="${CMAKE_CURRENT_SOURCE_DIR}/corpus")

if(HDMAP_FUZZ)
  foreach(_t drive_log upload_stream projector_yaml error_details page_token)
    add_executable(${_t}_fuzz ${_t}_fuzz.cpp)
    target_compile_definitions(${_t}_fuzz PRIVATE HDMAP_FUZZ_ENTRY)
    target_include_directories(${_t}_fuzz PRIVATE ${PROJECT_SOURCE_DIR}/server/src)
    target_link_libraries(${_t}_fuzz PRIVATE ${_hdmap_fuzz_deps})
    target_link_options(${_t}_fuzz PRIVATE -fsanitize=fuzzer)
  endforeach()
  target_sources(drive_log_fuzz PRIVATE log_repack.cpp)
  target_sources(upload_stream_fuzz PRIVATE log_repack.cpp ${PROJECT_SOURCE_DIR}/server/src/log_stream_validator.cpp)
  target_sources(page_token_fuzz PRIVATE ${PROJECT_SOURCE_DIR}/server/src/page_token.cpp)
endif()
