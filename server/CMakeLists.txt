# hdmap_server: the gRPC service (thin handlers over the storage interfaces), its config loader
# and token auth. hdmapd: its executable.
hdmap_add_library(hdmap_server
  SOURCES
    src/config.cpp
    src/auth.cpp
    src/executor.cpp
    src/projection.cpp
    src/convert.cpp
    src/log_stream_validator.cpp
    src/map_service.cpp
    src/page_token.cpp
    src/metrics.cpp
    src/upload_reactor.cpp
    src/stream_reactors.cpp
    src/tile_raster.cpp
    src/web_server.cpp
    ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp
  PUBLIC_DEPS hdmap::core hdmap::storage hdmap::workers gRPC::grpc++
  PRIVATE_DEPS hdmap::proto_grpc hdmap::projector_yaml hdmap::logio hdmap::codec hdmap::error_details hdmap::geo gRPC::grpc++_reflection spdlog::spdlog
               yaml-cpp nlohmann_json::nlohmann_json hdmap::digest PkgConfig::HTTPLIB PkgConfig::CAIRO)
target_include_directories(hdmap_server PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)

# The review page's files, built into hdmapd (server/src/web_assets.hpp). Leaflet comes from
# Debian's libjs-leaflet.
set(HDMAP_LEAFLET_DIR /usr/share/javascript/leaflet CACHE PATH "libjs-leaflet's files")
if(NOT EXISTS ${HDMAP_LEAFLET_DIR}/leaflet.min.js)
  message(FATAL_ERROR "hdmap: Leaflet not found in ${HDMAP_LEAFLET_DIR}. Install the Debian package 'libjs-leaflet'.")
endif()
set(web_files ${CMAKE_CURRENT_SOURCE_DIR}/web/index.html ${CMAKE_CURRENT_SOURCE_DIR}/web/app.js
              ${CMAKE_CURRENT_SOURCE_DIR}/web/app.css ${HDMAP_LEAFLET_DIR}/leaflet.min.js ${HDMAP_LEAFLET_DIR}/leaflet.css)
string(REPLACE ";" "|" web_files_arg "${web_files}")
add_custom_command(
  OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp
  COMMAND ${CMAKE_COMMAND} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp -DFILES=${web_files_arg}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/web/embed_assets.cmake
  DEPENDS ${web_files} ${CMAKE_CURRENT_SOURCE_DIR}/web/embed_assets.cmake
  COMMENT "Embedding the review page's files"
  VERBATIM)
hdmap_add_executable(hdmapd SOURCES src/hdmapd_main.cpp DEPS hdmap::server hdmap::proto_grpc CLI11::CLI11)
