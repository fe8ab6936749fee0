# hdmap_add_library(NAME SOURCES ... [PUBLIC_DEPS ...] [PRIVATE_DEPS ...] [INCLUDE_DIR dir])
#   A static library with C++20, strict warnings (errors) on project code only, its own include/
#   directory as the only public include path, and an hdmap::<short> alias (hdmap_core -> hdmap::core).
# hdmap_add_executable(NAME SOURCES ... [DEPS ...])
# hdmap_add_test(NAME SOURCES ... [DEPS ...] [LABELS ...])
#   A gtest executable registered with ctest through gtest_discover_tests, labelled (unit, integration, e2e).

function(hdmap_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic)
  if(HDMAP_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
endfunction()

function(hdmap_add_library name)
  cmake_parse_arguments(A "" "INCLUDE_DIR" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${name} STATIC ${A_SOURCES})
  if(NOT A_INCLUDE_DIR)
    set(A_INCLUDE_DIR ${CMAKE_CURRENT_SOURCE_DIR}/include)
  endif()
  target_include_directories(${name} PUBLIC ${A_INCLUDE_DIR} ${HDMAP_GENERATED_DIR})
  target_link_libraries(${name} PUBLIC ${A_PUBLIC_DEPS} PRIVATE ${A_PRIVATE_DEPS})
  hdmap_warnings(${name})
  string(REGEX REPLACE "^hdmap_" "" short ${name})
  add_library(hdmap::${short} ALIAS ${name})
endfunction()

function(hdmap_add_executable name)
  cmake_parse_arguments(A "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${A_SOURCES})
  target_include_directories(${name} PRIVATE ${HDMAP_GENERATED_DIR})
  target_link_libraries(${name} PRIVATE ${A_DEPS})
  hdmap_warnings(${name})
endfunction()

function(hdmap_add_test name)
  cmake_parse_arguments(A "" "" "SOURCES;DEPS;LABELS;PROPERTIES" ${ARGN})
  if(NOT A_LABELS)
    set(A_LABELS unit)
  endif()
  add_executable(${name} ${A_SOURCES})
  target_include_directories(${name} PRIVATE ${HDMAP_GENERATED_DIR} ${PROJECT_SOURCE_DIR}/tests)
  target_link_libraries(${name} PRIVATE ${A_DEPS} GTest::gtest GTest::gmock GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    HDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    HDMAP_BINARY_DIR="${PROJECT_BINARY_DIR}")
  hdmap_warnings(${name})
  gtest_discover_tests(${name} PROPERTIES LABELS "${A_LABELS}" ${A_PROPERTIES}
                       DISCOVERY_TIMEOUT 60)
endfunction()
