cmake_minimum_required(VERSION 3.22)
project(hdmap VERSION 0.1.0 LANGUAGES C CXX
  DESCRIPTION "HD map maintenance service: tiled NDT maps, change detection, versioned tiles")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(HDMAP_BUILD_TESTS "Build the tests" ON)
option(HDMAP_BUILD_BENCH "Build hdmap-bench" ON)
option(HDMAP_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(HDMAP_WERROR "Treat warnings in project code as errors" ON)
option(HDMAP_FUZZ "Build libFuzzer targets (clang only; tools/fuzz.sh)" OFF)

find_program(HDMAP_CCACHE ccache)
if(HDMAP_CCACHE)
  # Paths under the source tree are hashed relative to it (and the working directory not at all),
  # so two clones of the repository (a work tree and CI's fresh clone) share cache entries.
  set(_hdmap_ccache ${CMAKE_COMMAND} -E env CCACHE_BASEDIR=${CMAKE_SOURCE_DIR} CCACHE_NOHASHDIR=true
      ${HDMAP_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${_hdmap_ccache})
  set(CMAKE_C_COMPILER_LAUNCHER ${_hdmap_ccache})
endif()

if(HDMAP_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "HDMAP_FUZZ needs clang (CXX=clang++); see tools/fuzz.sh")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

if(HDMAP_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(HdmapDependencies)
include(HdmapTargets)

set(HDMAP_GENERATED_DIR ${CMAKE_CURRENT_BINARY_DIR}/generated)
configure_file(cmake/version.hpp.in ${HDMAP_GENERATED_DIR}/hdmap/version.hpp @ONLY)

if(HDMAP_BUILD_TESTS)
  enable_testing()
  include(GoogleTest)
endif()

# Layering (docs/architecture.md): core <- storage <- workers <- server; client <- proto + codec.
add_subdirectory(proto)
add_subdirectory(core)
add_subdirectory(storage)
add_subdirectory(workers)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(tools)
if(HDMAP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
