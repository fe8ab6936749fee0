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
  PUBLIC_DEPS hdmap::core hdmap::storage hdmap::workers gRPC::grpc++
  PRIVATE_DEPS hdmap::proto_grpc hdmap::projector_yaml hdmap::logio hdmap::codec hdmap::geo gRPC::grpc++_reflection spdlog::spdlog
               yaml-cpp nlohmann_json::nlohmann_json hdmap::digest PkgConfig::HTTPLIB)
hdmap_add_executable(hdmapd SOURCES src/hdmapd_main.cpp DEPS hdmap::server hdmap::proto_grpc CLI11::CLI11)
