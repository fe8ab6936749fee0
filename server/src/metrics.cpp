#include "metrics.hpp"

#include <httplib.h>

#include <cstdio>
#include <sstream>
#include <thread>

namespace hdmap::server {
namespace {

// A label value in the exposition format: backslash, double quote and newline escaped.
std::string Escape(std::string_view v) {
  std::string out;
  for (char c : v) {
    if (c == '\\' || c == '"') out.push_back('\\');
    if (c == '\n') {
      out += "\\n";
      continue;
    }
    out.push_back(c);
  }
  return out;
}

std::string Number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

void Family(std::ostringstream& os, const std::string& name, const char* type, const std::string& help) {
  os << "# HELP " << name << " " << help << "\n# TYPE " << name << " " << type << "\n";
}

}  // namespace

const std::vector<double>& RpcMetrics::LatencyBuckets() {
  static const std::vector<double> b = {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1,
                                        0.25,  0.5,    1.0,   2.5,  5.0,   10.0, 60.0};
  return b;
}

void RpcMetrics::ObserveRpc(std::string_view method, StatusCode code, double seconds) {
  const auto& bounds = LatencyBuckets();
  std::lock_guard<std::mutex> lock(mu_);
  ++requests_[{std::string(method), std::string(StatusCodeName(code))}];
  Histogram& h = latency_[std::string(method)];
  if (h.buckets.empty()) h.buckets.assign(bounds.size(), 0);
  for (size_t i = 0; i < bounds.size(); ++i) {
    if (seconds <= bounds[i]) {
      ++h.buckets[i];
      break;
    }
  }
  ++h.count;
  h.sum += seconds;
}

void RpcMetrics::AddUploadBytes(uint64_t bytes) {
  std::lock_guard<std::mutex> lock(mu_);
  upload_bytes_ += bytes;
}

void RpcMetrics::AddUploadResume() {
  std::lock_guard<std::mutex> lock(mu_);
  ++upload_resumes_;
}

std::string RpcMetrics::Render(const std::vector<GaugeFamily>& gauges) const {
  std::ostringstream os;
  {
    std::lock_guard<std::mutex> lock(mu_);
    Family(os, "hdmap_rpc_requests_total", "counter", "RPCs finished, by method and gRPC status code.");
    for (const auto& [k, n] : requests_) {
      os << "hdmap_rpc_requests_total{method=\"" << Escape(k.first) << "\",code=\"" << Escape(k.second) << "\"} " << n
         << "\n";
    }
    Family(os, "hdmap_rpc_duration_seconds", "histogram",
           "Time from the start of an RPC to its status, by method (streams: their whole life).");
    const auto& bounds = LatencyBuckets();
    for (const auto& [method, h] : latency_) {
      const std::string m = Escape(method);
      uint64_t cumulative = 0;
      for (size_t i = 0; i < bounds.size(); ++i) {
        cumulative += h.buckets[i];
        os << "hdmap_rpc_duration_seconds_bucket{method=\"" << m << "\",le=\"" << Number(bounds[i]) << "\"} "
           << cumulative << "\n";
      }
      os << "hdmap_rpc_duration_seconds_bucket{method=\"" << m << "\",le=\"+Inf\"} " << h.count << "\n";
      os << "hdmap_rpc_duration_seconds_sum{method=\"" << m << "\"} " << Number(h.sum) << "\n";
      os << "hdmap_rpc_duration_seconds_count{method=\"" << m << "\"} " << h.count << "\n";
    }
    Family(os, "hdmap_upload_bytes_total", "counter", "Drive-log bytes acknowledged to uploaders (durable).");
    os << "hdmap_upload_bytes_total " << upload_bytes_ << "\n";
    Family(os, "hdmap_upload_resumes_total", "counter", "Upload streams that resumed an existing upload.");
    os << "hdmap_upload_resumes_total " << upload_resumes_ << "\n";
  }
  for (const auto& g : gauges) {
    Family(os, g.name, g.type.c_str(), g.help);
    for (const auto& s : g.samples) {
      os << g.name;
      if (!s.labels.empty()) {
        os << "{";
        for (size_t i = 0; i < s.labels.size(); ++i) {
          os << (i ? "," : "") << s.labels[i].first << "=\"" << Escape(s.labels[i].second) << "\"";
        }
        os << "}";
      }
      os << " " << Number(s.value) << "\n";
    }
  }
  return os.str();
}

// ------------------------------------------------------------------------------ endpoint

struct MetricsEndpoint::Impl {
  httplib::Server http;
  std::thread thread;
  int port = 0;
};

Result<std::pair<std::string, int>> ParseListen(const std::string& listen, const std::string& key) {
  const size_t colon = listen.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == listen.size()) {
    return Status::InvalidArgument(key + ": expected host:port, got '" + listen + "'");
  }
  std::string host = listen.substr(0, colon);
  if (host.size() > 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  int port = 0;
  try {
    size_t used = 0;
    port = std::stoi(listen.substr(colon + 1), &used);
    if (used != listen.size() - colon - 1 || port < 0 || port > 65535) throw std::out_of_range("port");
  } catch (const std::exception&) {
    return Status::InvalidArgument(key + ": bad port in '" + listen + "'");
  }
  return std::make_pair(host, port);
}

Result<std::unique_ptr<MetricsEndpoint>> MetricsEndpoint::Start(const std::string& listen,
                                                                std::function<std::string()> render) {
  HDMAP_ASSIGN_OR_RETURN(auto host_port, ParseListen(listen, "metrics.listen"));
  const auto& [host, port] = host_port;
  auto impl = std::make_unique<Impl>();
  // SO_REUSEADDR only: cpp-httplib's default adds SO_REUSEPORT (a second server would share the port).
  impl->http.set_socket_options([](int sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  });
  impl->http.Get("/metrics", [render](const httplib::Request&, httplib::Response& res) {
    res.set_content(render(), "text/plain; version=0.0.4; charset=utf-8");
  });
  impl->http.Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_content("hdmapd metrics: GET /metrics\n", "text/plain");
  });
  if (port == 0) {
    impl->port = impl->http.bind_to_any_port(host);
  } else {
    impl->port = impl->http.bind_to_port(host, port) ? port : -1;
  }
  if (impl->port <= 0) return Status::Unavailable("metrics.listen: cannot bind " + listen);
  Impl* raw = impl.get();
  impl->thread = std::thread([raw] { raw->http.listen_after_bind(); });
  return std::unique_ptr<MetricsEndpoint>(new MetricsEndpoint(std::move(impl)));
}

MetricsEndpoint::MetricsEndpoint(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
MetricsEndpoint::~MetricsEndpoint() { Stop(); }
int MetricsEndpoint::port() const { return impl_->port; }

void MetricsEndpoint::Stop() {
  if (!impl_ || !impl_->thread.joinable()) return;
  impl_->http.stop();
  impl_->thread.join();
}

}  // namespace hdmap::server
