# Tests: one folder per area, each with its own CMakeLists.txt (so areas evolve independently).
# Labels: unit (fast, hermetic), integration (real servers on 127.0.0.1), e2e.
foreach(area smoke layering core geo codec storage server client tools import workers fuzz e2e)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    add_subdirectory(${area})
  endif()
endforeach()
