/// @file map_service.hpp
/// @brief The hdmap.v1.MapService implementation (gRPC callback API) and the server wrapper
/// that hdmapd and the integration tests start.
///
/// Handlers are thin: validate, call a lower layer, translate the result. hdmap::Status maps to
/// grpc::Status in exactly one place (ToGrpcStatus).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <grpcpp/grpcpp.h>

#include "hdmap/core/status.hpp"

namespace hdmap::server {

/// The one mapping from hdmap::Status to grpc::Status (same canonical codes).
grpc::Status ToGrpcStatus(const Status& s);

struct ServerConfig {
  std::string listen_address = "127.0.0.1:50051";  ///< host:port; port 0 picks a free port
};

/// A running gRPC server with MapService, grpc.health.v1 and server reflection.
class MapServer {
 public:
  /// Starts listening. Errors: UNAVAILABLE when the address cannot be bound.
  static Result<std::unique_ptr<MapServer>> Start(const ServerConfig& config);
  ~MapServer();
  /// The bound port (useful with port 0).
  int port() const { return port_; }
  /// Graceful shutdown: stops accepting, waits for in-flight calls (up to `deadline_ms`).
  void Shutdown(int deadline_ms = 5000);
  void Wait();

 private:
  MapServer() = default;
  struct State;
  std::unique_ptr<State> state_;
  int port_ = 0;
};

}  // namespace hdmap::server
