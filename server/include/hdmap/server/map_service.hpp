/// @file map_service.hpp
/// @brief The hdmap.v1.MapService implementation (gRPC callback API) and the server wrapper
/// that hdmapd and the integration tests start. docs/api.md documents every RPC.
///
/// Handlers are thin: authenticate, validate every field, call the storage interfaces
/// (hdmap/storage/stores.hpp), translate the result. hdmap::Status maps to grpc::Status in
/// exactly one place (ToGrpcStatus). Blocking storage work runs on a thread pool
/// (server.worker_threads), never on gRPC's callback threads.
///
/// @code
///   ServerConfig config;
///   config.listen_address = "127.0.0.1:0";
///   config.storage.root = "/var/lib/hdmap";
///   config.auth.tokens_file = "/etc/hdmap/tokens.yaml";
///   HDMAP_ASSIGN_OR_RETURN(auto server, MapServer::Start(config));
///   std::cout << server->port();
///   server->Shutdown();   // graceful: stops accepting, ends streams, checkpoints uploads
/// @endcode
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include <google/protobuf/descriptor.h>
#include <grpcpp/grpcpp.h>

#include "hdmap/core/status.hpp"
#include "hdmap/server/config.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::server {

/// The one mapping from hdmap::Status to grpc::Status: the same canonical code and message, and
/// the error's detail as google.rpc.Status details (hdmap/errordetails/error_details.hpp).
grpc::Status ToGrpcStatus(const Status& s);

/// An INVALID_ARGUMENT / OUT_OF_RANGE error without a field gets one when its message starts with
/// a path into the request ("region.map_box.min_x is nan", "map_id: ..."): the path's first name
/// must be a field of `request` (the RPC's request type). Other statuses are returned unchanged.
Status InferField(const google::protobuf::Descriptor* request, Status s);

/// A running gRPC server with MapService, grpc.health.v1 and server reflection.
class MapServer {
 public:
  /// Validates `config`, opens the embedded store at storage.root (no store when empty: only
  /// GetServerInfo and health work), loads the tokens file and TLS files, and starts listening.
  /// Errors: INVALID_ARGUMENT (config), NOT_FOUND (a file), UNAVAILABLE (cannot bind), the
  /// store's errors.
  static Result<std::unique_ptr<MapServer>> Start(const ServerConfig& config);
  /// As above with the given stores (tests; other backends). config.storage is then ignored
  /// except storage.root, which (when set) holds the server's upload checkpoints.
  static Result<std::unique_ptr<MapServer>> Start(const ServerConfig& config, storage::Stores stores);
  ~MapServer();
  /// The bound port (useful with port 0).
  int port() const { return port_; }
  /// The bound port of the metrics endpoint (0 when metrics.listen is empty).
  int metrics_port() const;
  /// The bound port of the review page and its JSON API (0 when http.listen is empty).
  int http_port() const;
  /// Graceful shutdown: health NOT_SERVING, new calls refused, streams ended with UNAVAILABLE
  /// after their current message (uploads checkpointed), in-flight calls get `deadline_ms`
  /// (-1: config.shutdown_grace_ms), then the pool drains. Idempotent.
  void Shutdown(int64_t deadline_ms = -1);
  void Wait();
  /// Runs the periodic maintenance now (upload expiry, otherwise every uploads.sweep_interval_s;
  /// the orphan-blob sweep, otherwise every storage.blob_sweep_interval_s):
  /// for tests and operators' tools.
  void RunMaintenance();

 private:
  MapServer() = default;
  struct State;
  std::unique_ptr<State> state_;
  int port_ = 0;
};

}  // namespace hdmap::server
