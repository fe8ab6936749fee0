# hdmap_client: the C++ client library (proto + codec only; never storage, workers or server).
hdmap_add_library(hdmap_client
  SOURCES src/map_client.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS hdmap::proto_grpc)

# hdmapctl: one file per subcommand group (docs/cli.md). May link what its subcommands need.
hdmap_add_executable(hdmapctl
  SOURCES hdmapctl/main.cpp hdmapctl/server_cmd.cpp hdmapctl/register_cmd.cpp hdmapctl/sim_cmd.cpp
  DEPS hdmap::client hdmap::cloud_io hdmap::core hdmap::sim CLI11::CLI11 nlohmann_json::nlohmann_json)
