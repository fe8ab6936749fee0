# Finds every third-party package hdmap uses. Each failure names the Debian 12 package to install
# (all of them are listed in deploy/apt-packages.txt; `deploy/install-deps.sh` installs them).

macro(hdmap_find NAME DEBIAN_PKG)
  find_package(${NAME} ${ARGN} QUIET)
  if(NOT ${NAME}_FOUND)
    message(FATAL_ERROR "hdmap: ${NAME} not found. Install the Debian package '${DEBIAN_PKG}' "
                        "(or run deploy/install-deps.sh).")
  endif()
endmacro()

list(APPEND CMAKE_MODULE_PATH
  /usr/lib/x86_64-linux-gnu/cmake/OpenVDB   # FindOpenVDB.cmake (no config file in Debian)
  /usr/share/cmake/geographiclib)           # FindGeographicLib.cmake

find_package(Threads REQUIRED)
hdmap_find(Eigen3 libeigen3-dev 3.3 NO_MODULE)
# TBB before OpenVDB: OpenVDB's FindTBB otherwise defines a partial TBB::tbb.
hdmap_find(TBB libtbb-dev CONFIG)
hdmap_find(OpenVDB libopenvdb-dev)
hdmap_find(draco libdraco-dev CONFIG)
hdmap_find(Protobuf "libprotobuf-dev protobuf-compiler")
hdmap_find(gRPC "libgrpc++-dev protobuf-compiler-grpc" CONFIG)
hdmap_find(GeographicLib libgeographiclib-dev)
hdmap_find(spdlog libspdlog-dev CONFIG)
hdmap_find(CLI11 libcli11-dev CONFIG)
hdmap_find(yaml-cpp libyaml-cpp-dev CONFIG)
hdmap_find(SQLite3 libsqlite3-dev)
hdmap_find(PostgreSQL libpq-dev)           # libpq: the PostgreSQL metadata backend
hdmap_find(CURL libcurl4-openssl-dev)      # S3 blobs (SigV4 signing)
hdmap_find(OpenSSL libssl-dev)               # OpenSSL::Crypto: SHA-256 of uploads and blobs
hdmap_find(nlohmann_json nlohmann-json3-dev CONFIG)
hdmap_find(ZLIB zlib1g-dev)
find_package(PkgConfig REQUIRED)
pkg_check_modules(XXHASH QUIET IMPORTED_TARGET libxxhash)
if(NOT XXHASH_FOUND)
  message(FATAL_ERROR "hdmap: libxxhash not found. Install the Debian package 'libxxhash-dev'.")
endif()
# cpp-httplib (Debian builds it as a library): hdmapd's /metrics endpoint.
pkg_check_modules(HTTPLIB QUIET IMPORTED_TARGET cpp-httplib)
if(NOT HTTPLIB_FOUND)
  message(FATAL_ERROR "hdmap: cpp-httplib not found. Install the Debian package 'libcpp-httplib-dev'.")
endif()
# libcairo2-dev (pkg-config cairo): `hdmapctl changes render` and the review page's tile rasters.
pkg_check_modules(CAIRO QUIET IMPORTED_TARGET cairo)
if(NOT CAIRO_FOUND)
  message(FATAL_ERROR "hdmap: cairo not found. Install the Debian package 'libcairo2-dev'.")
endif()
# PCL: only tools/ and tests (PCD/PLY io, the PCL NDT baseline). VTK would drag in Qt and MPI.
set(CMAKE_DISABLE_FIND_PACKAGE_VTK ON)
find_package(PCL 1.13 QUIET COMPONENTS common filters kdtree search registration io)
if(NOT PCL_FOUND)
  message(FATAL_ERROR "hdmap: PCL 1.13 not found. Install the Debian package 'libpcl-dev'.")
endif()
if(HDMAP_BUILD_TESTS)
  # GDAL/OGR (what QGIS reads GeoJSON with): the review page's GeoJSON export is read back by it.
  hdmap_find(GDAL libgdal-dev CONFIG)
  hdmap_find(GTest "libgtest-dev libgmock-dev" CONFIG)
endif()
if(HDMAP_BUILD_BENCH)
  hdmap_find(benchmark libbenchmark-dev CONFIG)
endif()

if(NOT TARGET GeographicLib::GeographicLib)
  add_library(GeographicLib::GeographicLib INTERFACE IMPORTED)
  set_target_properties(GeographicLib::GeographicLib PROPERTIES
    INTERFACE_INCLUDE_DIRECTORIES "${GeographicLib_INCLUDE_DIRS}"
    INTERFACE_LINK_LIBRARIES "${GeographicLib_LIBRARIES}")
endif()
# One interface target for PCL so its include dirs and definitions never leak into other targets.
if(NOT TARGET hdmap_pcl)
  add_library(hdmap_pcl INTERFACE)
  target_include_directories(hdmap_pcl SYSTEM INTERFACE ${PCL_INCLUDE_DIRS})
  target_compile_definitions(hdmap_pcl INTERFACE ${PCL_DEFINITIONS})
  target_link_libraries(hdmap_pcl INTERFACE ${PCL_LIBRARIES})
  add_library(hdmap::pcl ALIAS hdmap_pcl)
endif()
