// hdmapd: the hdmap map service. Serves hdmap.v1.MapService, grpc.health.v1 and reflection.
// Configuration: one YAML file (--config; strict, see deploy/hdmap.example.yaml), flags override it.
// SIGTERM/SIGINT shut it down gracefully (health NOT_SERVING, streams ended after their current
// message, uploads checkpointed, in-flight calls finish within server.shutdown_grace_ms), exit 0.
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <thread>

#include <grpcpp/grpcpp.h>
#include <CLI/CLI.hpp>

#include "grpc/health/v1/health.grpc.pb.h"

#include "hdmap/server/auth.hpp"
#include "hdmap/server/config.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/version.hpp"
#include "hdmap/workers/pipeline_settings.hpp"

namespace {
volatile std::sig_atomic_t g_stop = 0;
void OnSignal(int) { g_stop = 1; }

// grpc.health.v1 Check against a running hdmapd (the container health check): exit 0 SERVING,
// 1 NOT_SERVING, 2 unreachable. Plaintext only (with TLS, use hdmapctl --ca-cert health).
int HealthCheck(const std::string& address) {
  auto channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(3));
  grpc::health::v1::HealthCheckRequest req;
  grpc::health::v1::HealthCheckResponse resp;
  const grpc::Status s = stub->Check(&ctx, req, &resp);
  if (!s.ok()) {
    std::fprintf(stderr, "hdmapd: health check of %s: %s\n", address.c_str(), s.error_message().c_str());
    return 2;
  }
  std::printf("%s\n", grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status()).c_str());
  return resp.status() == grpc::health::v1::HealthCheckResponse::SERVING ? 0 : 1;
}
// `hdmapd migrate-store --from DIR --config NEW.yaml`: copies the embedded store at DIR into the
// (empty) store NEW.yaml describes (storage.*: PostgreSQL, S3), then exits: 0 done, 1 the copy
// failed (nothing committed in the destination: run it again), 2 bad arguments or config.
int MigrateStore(const std::string& from_dir, const hdmap::server::ServerConfig& config) {
  namespace fs = std::filesystem;
  if (!fs::is_regular_file(fs::path(from_dir) / "hdmap.db")) {
    std::fprintf(stderr, "hdmapd: migrate-store: %s holds no embedded store (no hdmap.db)\n", from_dir.c_str());
    return 2;
  }
  if (config.storage.root.empty()) {
    std::fprintf(stderr, "hdmapd: migrate-store: the destination config has no storage.root\n");
    return 2;
  }
  auto to = hdmap::server::MakeStoreConfig(config);
  if (!to.ok()) {
    std::fprintf(stderr, "hdmapd: migrate-store: %s\n", to.status().ToString().c_str());
    return 2;
  }
  hdmap::storage::EmbeddedStoreConfig from;
  from.root = from_dir;
  from.fsync = config.storage.fsync;
  auto stats = hdmap::storage::CopyStore(from, *to);
  if (!stats.ok()) {
    std::fprintf(stderr, "hdmapd: migrate-store: %s\n", stats.status().ToString().c_str());
    return 1;
  }
  std::printf(
      "copied %llu maps, %llu tile versions, %llu blobs (%llu bytes), %llu jobs, %llu uploads, %llu logs, "
      "%llu reports, %llu regions\n",
      static_cast<unsigned long long>(stats->maps), static_cast<unsigned long long>(stats->tile_versions),
      static_cast<unsigned long long>(stats->blobs), static_cast<unsigned long long>(stats->blob_bytes),
      static_cast<unsigned long long>(stats->jobs), static_cast<unsigned long long>(stats->uploads),
      static_cast<unsigned long long>(stats->logs), static_cast<unsigned long long>(stats->reports),
      static_cast<unsigned long long>(stats->regions));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hdmapd: the hdmap map service"};
  std::string config_path, listen, data_dir, tokens, log_level;
  std::string health_address;
  bool print_port = false, hash_token = false, describe_pipeline = false;
  app.add_option("--config", config_path, "YAML config file (deploy/hdmap.example.yaml)");
  app.add_option("--listen", listen, "host:port to listen on, overrides server.listen (port 0: any free port)");
  app.add_option("--data-dir", data_dir, "store directory, overrides storage.root");
  app.add_option("--tokens", tokens, "tokens file, overrides auth.tokens_file");
  app.add_option("--log-level", log_level, "trace|debug|info|warn|error|off, overrides server.log_level");
  app.add_flag("--print-port", print_port,
               "print the bound port on stdout once listening (and, with http.listen, a second line 'http PORT')");
  app.add_flag("--hash-token", hash_token, "read a token from stdin, print its SHA-256 for the tokens file, exit");
  app.add_flag("--describe-pipeline", describe_pipeline,
               "print every workers.pipeline setting with its default, range and meaning (Markdown), exit");
  app.add_option("--health-check", health_address,
                 "check a running hdmapd at host:port (grpc.health.v1), exit 0 if SERVING");
  app.set_version_flag("--version", std::string("hdmapd ") + hdmap::kVersion);
  std::string migrate_from;
  auto* migrate = app.add_subcommand(
      "migrate-store",
      "copy the embedded store at --from into the empty store --config describes (PostgreSQL, S3), exit");
  migrate->add_option("--from", migrate_from, "root of the embedded store to copy (stop its hdmapd first)")->required();
  migrate->fallthrough();  // --config (and the other flags) may follow the subcommand
  CLI11_PARSE(app, argc, argv);

  if (!health_address.empty()) return HealthCheck(health_address);
  if (describe_pipeline) {
    std::printf("%s", hdmap::workers::DescribePipelineSettings().c_str());
    return 0;
  }
  if (hash_token) {
    std::string token;
    std::getline(std::cin, token);
    while (!token.empty() && (token.back() == '\r' || token.back() == ' ')) token.pop_back();
    if (token.empty()) {
      std::fprintf(stderr, "hdmapd: --hash-token: no token on stdin\n");
      return 2;
    }
    std::printf("%s\n", hdmap::server::Sha256Hex(token).c_str());
    return 0;
  }

  auto loaded = hdmap::server::LoadServerConfigWith(config_path, [&](hdmap::server::ServerConfig& c) {
    if (!listen.empty()) c.listen_address = listen;
    if (!data_dir.empty()) c.storage.root = data_dir;
    if (!tokens.empty()) c.auth.tokens_file = tokens;
    if (!log_level.empty()) c.log_level = log_level;
  });
  if (!loaded.ok()) {
    std::fprintf(stderr, "hdmapd: %s\n", loaded.status().ToString().c_str());
    return 2;
  }
  const hdmap::server::ServerConfig& config = *loaded;
  if (migrate->parsed()) return MigrateStore(migrate_from, config);

  std::signal(SIGTERM, OnSignal);
  std::signal(SIGINT, OnSignal);
  auto server = hdmap::server::MapServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "hdmapd: %s\n", server.status().ToString().c_str());
    return 2;
  }
  if (print_port) {
    std::printf("%d\n", (*server)->port());
    if ((*server)->http_port() > 0) std::printf("http %d\n", (*server)->http_port());
    std::fflush(stdout);
  }
  while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(50));
  (*server)->Shutdown();
  return 0;
}
