/// @file map_client.hpp
/// @brief C++ client of hdmapd. gRPC types stay inside; callers get hdmap::Result values.
///
/// @code
///   auto client = hdmap::client::MapClient::Connect("127.0.0.1:50051");
///   auto info = client->GetServerInfo();
///   if (info.ok()) std::cout << info->version;
/// @endcode
/// Thread-safe: one MapClient may be used from several threads.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "hdmap/core/status.hpp"

namespace hdmap::client {

struct ClientConfig {
  int deadline_ms = 10000;  ///< per-RPC deadline
};

struct ServerInfo {
  std::string version;
  int64_t start_time_ns = 0;
  std::vector<std::string> features;
};

class MapClient {
 public:
  /// Creates a channel to `address` (host:port). Connection happens lazily on the first call.
  static std::unique_ptr<MapClient> Connect(const std::string& address, const ClientConfig& config = {});
  ~MapClient();
  /// Errors: UNAVAILABLE (no server), DEADLINE_EXCEEDED mapped to UNAVAILABLE, others as sent.
  Result<ServerInfo> GetServerInfo();

 private:
  MapClient() = default;
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace hdmap::client
