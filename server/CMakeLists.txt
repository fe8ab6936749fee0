# hdmap_server: the gRPC service (thin handlers). hdmapd: its executable.
hdmap_add_library(hdmap_server
  SOURCES src/map_service.cpp
  PUBLIC_DEPS hdmap::core gRPC::grpc++
  PRIVATE_DEPS hdmap::proto_grpc gRPC::grpc++_reflection)
hdmap_add_executable(hdmapd SOURCES src/hdmapd_main.cpp DEPS hdmap::server CLI11::CLI11)
