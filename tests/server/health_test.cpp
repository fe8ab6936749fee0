// The health service follows the store: hdmapd over PostgreSQL (a server of the test's own), the
// database paused mid-run. grpc.health.v1 says NOT_SERVING within a few probe intervals, the
// metrics page says hdmap_store_up 0, and both recover on their own once the database is back,
// with no restart of hdmapd.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <thread>

#include "service_fixtures.hpp"
#include "testing/pg_server.hpp"

// Last: it pulls in <resolv.h>, whose _res macro breaks Eigen headers included after it.
#include <httplib.h>

namespace {

namespace t = hdmap::testing;

// Polls `check` until it returns true or `seconds` pass.
bool Eventually(const std::function<bool()>& check, double seconds) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(seconds);
  while (std::chrono::steady_clock::now() < end) {
    if (check()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return check();
}

// hdmap_store_up from GET /metrics (-1: no page or no such line).
double StoreUp(const hdmap::server::MapServer& server) {
  httplib::Client http("127.0.0.1", server.metrics_port());
  auto r = http.Get("/metrics");
  if (!r || r->status != 200) return -1;
  const size_t at = r->body.find("\nhdmap_store_up ");
  return at == std::string::npos ? -1 : std::stod(r->body.substr(at + 16));
}

TEST(HealthFollowsTheStore, NotServingWhilePostgresIsDownServingOnceItIsBack) {
  t::PgServer pg("health");
  ASSERT_TRUE(pg.ok());
  t::TempDir dir;
  hdmap::server::ServerConfig config = t::TestConfig(dir.path());
  config.health_probe_ms = 100;
  config.metrics.listen = "127.0.0.1:0";
  std::filesystem::create_directories(config.storage.root);
  hdmap::storage::EmbeddedStoreConfig sc;
  sc.root = config.storage.root;
  sc.database_url = pg.url();
  sc.database_connections = 2;
  auto stores = hdmap::storage::OpenEmbeddedStore(sc);
  ASSERT_TRUE(stores.ok()) << stores.status().ToString();
  auto server = hdmap::server::MapServer::Start(config, *stores);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto client = t::ClientAs((*server)->port(), t::kReaderToken, 2000);
  auto health = [&](const std::string& service) {
    auto h = client->CheckHealth(service);
    return h.ok() ? *h : h.status().ToString();
  };
  ASSERT_EQ(health(""), "SERVING");
  ASSERT_TRUE(pg.Run("pause"));
  EXPECT_TRUE(Eventually([&] { return health("") == "NOT_SERVING"; }, 10)) << health("");
  EXPECT_EQ(health("hdmap.v1.MapService"), "NOT_SERVING");
  EXPECT_EQ(StoreUp(**server), 0.0);
  ASSERT_TRUE(pg.Run("resume"));
  EXPECT_TRUE(Eventually([&] { return health("") == "SERVING"; }, 10)) << health("");
  EXPECT_EQ(health("hdmap.v1.MapService"), "SERVING");
  EXPECT_EQ(StoreUp(**server), 1.0);
  (*server)->Shutdown();
}

}  // namespace
