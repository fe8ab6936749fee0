// hdmapd: the hdmap map service. Serves hdmap.v1.MapService, grpc.health.v1 and reflection.
// SIGTERM/SIGINT shut it down gracefully (in-flight calls finish), exit code 0.
#include <csignal>
#include <cstdio>
#include <thread>

#include <CLI/CLI.hpp>

#include "hdmap/server/map_service.hpp"
#include "hdmap/version.hpp"

namespace {
volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) { g_stop = 1; }
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hdmapd: the hdmap map service"};
  hdmap::server::ServerConfig config;
  app.add_option("--listen", config.listen_address, "host:port to listen on (port 0: any free port)");
  bool print_port = false;
  app.add_flag("--print-port", print_port, "print the bound port on stdout once listening");
  app.set_version_flag("--version", std::string("hdmapd ") + hdmap::kVersion);
  CLI11_PARSE(app, argc, argv);

  auto server = hdmap::server::MapServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "hdmapd: %s\n", server.status().ToString().c_str());
    return 2;
  }
  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  if (print_port) {
    std::printf("%d\n", (*server)->port());
    std::fflush(stdout);
  }
  std::fprintf(stderr, "hdmapd %s listening on port %d\n", hdmap::kVersion, (*server)->port());
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  std::fprintf(stderr, "hdmapd: shutting down\n");
  (*server)->Shutdown();
  return 0;
}
