// hdmapd's HTTP port (`http.listen`, off by default): the map engineer's review page and the
// JSON API it runs on (docs/review.md).
//
// The JSON API is a thin adapter over the gRPC service, not a second implementation: every
// request becomes a call to this server's own MapService over an in-process channel, with the
// caller's token as its `authorization` metadata, so authentication, roles, validation, access
// logging and metrics are the gRPC handlers' (one place decides what a role may do).
//   POST /api/v1/<Method>            any unary MapService method; body and reply are the request
//                                    and response messages in proto3 JSON (field names as in the
//                                    .proto); errors {"code": "NOT_FOUND", "message": ...} with
//                                    the matching HTTP status
//   GET  /api/v1/maps/M/tiles/IX/IY/raster.png?version=V
//                                    a top-down raster of one tile version (height shading of
//                                    its finest NDT layer), cached by content hash
//   GET  /api/v1/maps/M/regions.geojson?<ListChangeReports fields>
//                                    the filtered regions as RFC 7946 GeoJSON (WGS84 polygons)
//   GET  /api/v1/maps/M/regions/R/evidence/IX/IY/raster.png
//                                    the drive points region R holds aside in that tile (its
//                                    evidence, GetChangeReport include_held_tiles), the same way
//   GET  /api/v1/maps/M/geo?x=&y=    map frame -> lat/lon through the map's projector
//   GET  /api/session, POST /api/login {"token"}, POST /api/logout
// The token comes from an `Authorization: Bearer` header or from the HttpOnly, SameSite=Strict
// session cookie that /api/login sets (Secure under TLS); never from a URL. POSTs must be
// application/json and same-origin (Origin, when sent, must match Host): a cross-site form
// cannot ride on the cookie.
//
// Thread-safety: requests run on cpp-httplib's pool; the raster cache has its own mutex.
#pragma once

#include <grpcpp/grpcpp.h>

#include <functional>
#include <memory>
#include <string>

#include "hdmap/core/status.hpp"
#include "hdmap/server/auth.hpp"
#include "hdmap/server/config.hpp"

namespace hdmap::server {

struct WebOptions {
  HttpConfig http;
  std::string cert_file, key_file;  ///< HTTPS when both are set (the gRPC port's certificate)
  bool auth_enabled = true;
  /// A channel to this server's MapService (grpc::Server::InProcessChannel).
  std::shared_ptr<grpc::Channel> channel;
  /// Token -> principal (the server's TokenStore); used by /api/login and /api/session only.
  std::function<Result<Principal>(const std::string& token)> authenticate;
};

class WebServer {
 public:
  /// Binds options.http.listen and serves. Errors: INVALID_ARGUMENT (not host:port),
  /// NOT_FOUND (certificate files), UNAVAILABLE (cannot bind).
  static Result<std::unique_ptr<WebServer>> Start(WebOptions options);
  ~WebServer();
  int port() const;
  /// Stops accepting and waits for the requests in flight. Idempotent.
  void Stop();

 private:
  struct Impl;
  explicit WebServer(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hdmap::server
