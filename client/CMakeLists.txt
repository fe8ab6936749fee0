# hdmap_client: the C++ client library (proto, codec and the drive-log framing only; never storage,
# workers or server).
hdmap_add_library(hdmap_client
  SOURCES src/map_client.cpp src/local_tile_cache.cpp
  PUBLIC_DEPS hdmap::core hdmap::proto
  PRIVATE_DEPS hdmap::proto_grpc hdmap::codec hdmap::error_details hdmap::logformat hdmap::digest
               nlohmann_json::nlohmann_json)

# hdmapctl: one file per subcommand group (docs/cli.md). May link what its subcommands need.
hdmap_add_executable(hdmapctl
  SOURCES hdmapctl/main.cpp hdmapctl/server_cmd.cpp hdmapctl/register_cmd.cpp hdmapctl/sim_cmd.cpp
    hdmapctl/import_cmd.cpp hdmapctl/map_cmd.cpp hdmapctl/map_push_cmd.cpp hdmapctl/map_server_cmd.cpp
    hdmapctl/service_common.cpp hdmapctl/upload_cmd.cpp hdmapctl/jobs_cmd.cpp hdmapctl/tiles_cmd.cpp
    hdmapctl/tile_file_cmd.cpp
    hdmapctl/changes_cmd.cpp hdmapctl/changes_score_cmd.cpp hdmapctl/health_cmd.cpp hdmapctl/pipeline_cmd.cpp
  DEPS hdmap::workers hdmap::client hdmap::cloud_io hdmap::core hdmap::sim hdmap::import hdmap::mapmeta CLI11::CLI11 nlohmann_json::nlohmann_json
    hdmap::codec hdmap::geo yaml-cpp PkgConfig::CAIRO hdmap::pcl)
