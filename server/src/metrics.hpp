// hdmapd's Prometheus metrics: what the server counts as calls finish (RPCs by method and code
// with a latency histogram, upload bytes and resumes), rendered with the gauges a scrape samples
// from the store (queue depth, oldest queued job, per-map version and last commit) in the text
// exposition format 0.0.4. Served over HTTP by MetricsEndpoint on `metrics.listen` (off by
// default; no token: bind it to an address only the monitoring network reaches).
//
// Thread-safety: every method of RpcMetrics may be called concurrently (one mutex; a call records
// a handful of integers). Render is consistent per metric family, not across families.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <vector>

#include "hdmap/core/status.hpp"

namespace hdmap::server {

/// One sample of a gauge family: its labels (name, value) and value.
struct GaugeSample {
  std::vector<std::pair<std::string, std::string>> labels;
  double value = 0.0;
};
/// A family sampled at scrape time: a gauge, or a counter kept elsewhere (the tile cache's).
struct GaugeFamily {
  std::string name, help;
  std::string type = "gauge";
  std::vector<GaugeSample> samples;
};

class RpcMetrics {
 public:
  /// Upper bounds (s) of the latency histogram's buckets (+Inf follows).
  static const std::vector<double>& LatencyBuckets();

  void ObserveRpc(std::string_view method, StatusCode code, double seconds);
  void AddUploadBytes(uint64_t bytes);
  void AddUploadResume();

  /// The text exposition of the counters and histograms, then `gauges`.
  std::string Render(const std::vector<GaugeFamily>& gauges) const;

 private:
  struct Histogram {
    std::vector<uint64_t> buckets;  // cumulative at render time; per bucket here
    uint64_t count = 0;
    double sum = 0.0;
  };
  mutable std::mutex mu_;
  std::map<std::pair<std::string, std::string>, uint64_t> requests_;  // (method, code) -> calls
  std::map<std::string, Histogram> latency_;                          // method -> histogram
  uint64_t upload_bytes_ = 0, upload_resumes_ = 0;
};

/// "host:port" (IPv6 hosts in brackets; port 0 = any) of an HTTP listener configured under `key`.
/// Errors: INVALID_ARGUMENT naming `key`.
Result<std::pair<std::string, int>> ParseListen(const std::string& listen, const std::string& key);

/// A minimal HTTP server for GET /metrics (cpp-httplib, its own thread pool).
class MetricsEndpoint {
 public:
  /// Binds `listen` ("host:port"; port 0 picks one) and serves `render()` on GET /metrics.
  /// Errors: INVALID_ARGUMENT (not host:port), UNAVAILABLE (cannot bind).
  static Result<std::unique_ptr<MetricsEndpoint>> Start(const std::string& listen, std::function<std::string()> render);
  ~MetricsEndpoint();
  int port() const;
  void Stop();

 private:
  struct Impl;
  explicit MetricsEndpoint(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace hdmap::server
