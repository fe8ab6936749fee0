// ServerConfig: the strict YAML loader (unknown keys, duplicates, types and ranges fail naming the
// key), relative paths, and the example config in deploy/ that hdmapd ships with.
#include <gtest/gtest.h>

#include <fstream>

#include "hdmap/server/config.hpp"
#include "testing/temp_dir.hpp"

namespace {

using hdmap::StatusCode;
using hdmap::server::ParseServerConfig;

TEST(ServerConfig, ExampleFileLoadsWithDocumentedValues) {
  auto c = hdmap::server::LoadServerConfig(std::string(HDMAP_SOURCE_DIR) + "/deploy/hdmap.example.yaml");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c->listen_address, "0.0.0.0:50051");
  EXPECT_EQ(c->storage.root, "/var/lib/hdmap");
  EXPECT_EQ(c->auth.tokens_file, "/etc/hdmap/tokens.yaml");
  EXPECT_TRUE(c->auth.enabled);
  EXPECT_TRUE(c->tls.cert_file.empty());
  // The example documents the defaults: every value equals the struct's default.
  const hdmap::server::ServerConfig d;
  EXPECT_EQ(c->worker_threads, d.worker_threads);
  EXPECT_EQ(c->tile_cache_bytes, d.tile_cache_bytes);
  EXPECT_EQ(c->limits.max_message_bytes, d.limits.max_message_bytes);
  EXPECT_EQ(c->limits.max_chunk_bytes, d.limits.max_chunk_bytes);
  EXPECT_EQ(c->limits.max_points_per_frame, d.limits.max_points_per_frame);
  EXPECT_EQ(c->limits.max_upload_bytes, d.limits.max_upload_bytes);
  EXPECT_EQ(c->limits.min_timestamp_ns, d.limits.min_timestamp_ns);
  EXPECT_EQ(c->limits.max_timestamp_ns, d.limits.max_timestamp_ns);
  EXPECT_EQ(c->uploads.expire_after_s, d.uploads.expire_after_s);
  EXPECT_EQ(c->uploads.checkpoint_interval_bytes, d.uploads.checkpoint_interval_bytes);
  EXPECT_EQ(c->watch.poll_interval_ms, d.watch.poll_interval_ms);
}

TEST(ServerConfig, EmptyDocumentGivesDefaults) {
  auto c = ParseServerConfig("");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c->listen_address, "127.0.0.1:50051");
  EXPECT_TRUE(c->storage.root.empty());
}

TEST(ServerConfig, UnknownKeysFailNamingTheKey) {
  auto top = ParseServerConfig("servr:\n  listen: 1.2.3.4:5\n");
  ASSERT_EQ(top.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(top.status().message().find("servr"), std::string::npos) << top.status().message();
  auto nested = ParseServerConfig("limits:\n  max_mesage_bytes: 100000\n");
  ASSERT_EQ(nested.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(nested.status().message().find("limits.max_mesage_bytes"), std::string::npos);
  EXPECT_NE(nested.status().message().find("max_message_bytes"), std::string::npos) << "lists the known keys";
}

TEST(ServerConfig, OutOfRangeAndWrongTypesFailNamingTheKey) {
  struct Case {
    const char* yaml;
    const char* key;
  } cases[] = {
      {"limits:\n  max_message_bytes: 12\n", "limits.max_message_bytes"},
      {"server:\n  worker_threads: 0\n", "server.worker_threads"},
      {"server:\n  worker_threads: many\n", "server.worker_threads"},
      {"server:\n  worker_threads: 1.5\n", "server.worker_threads"},
      {"limits:\n  max_points_per_frame: -3\n", "limits.max_points_per_frame"},
      {"uploads:\n  expire_after_s: 0\n", "uploads.expire_after_s"},
      {"watch:\n  poll_interval_ms: 5\n", "watch.poll_interval_ms"},
      {"storage:\n  fsync: yes please\n", "storage.fsync"},
      {"server:\n  log_level: loud\n", "server.log_level"},
      {"server:\n  listen: nowhere\n", "server.listen"},
      {"tls:\n  cert_file: a.pem\n", "tls.key_file"},
      {"limits:\n  max_chunk_bytes: 16777216\n", "limits.max_chunk_bytes"},  // > max_message - 4 KiB
      {"server: [1, 2]\n", "server"},
  };
  for (const auto& c : cases) {
    auto r = ParseServerConfig(c.yaml);
    ASSERT_EQ(r.status().code(), StatusCode::kInvalidArgument) << c.yaml;
    EXPECT_NE(r.status().message().find(c.key), std::string::npos) << c.yaml << " -> " << r.status().message();
  }
}

TEST(ServerConfig, DuplicateKeysAndBadYamlFail) {
  auto dup = ParseServerConfig("server:\n  worker_threads: 2\n  worker_threads: 3\n");
  ASSERT_EQ(dup.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(dup.status().message().find("duplicate"), std::string::npos) << dup.status().message();
  EXPECT_EQ(ParseServerConfig("server: {listen: [").status().code(), StatusCode::kInvalidArgument);
}

TEST(ServerConfig, RelativePathsResolveAgainstTheConfigDirectory) {
  hdmap::testing::TempDir dir;
  const std::string path = dir.path() + "/hdmap.yaml";
  std::ofstream(path) << "storage:\n  root: data\nauth:\n  tokens_file: ../tokens.yaml\n"
                         "tls:\n  cert_file: /abs/cert.pem\n  key_file: key.pem\n";
  auto c = hdmap::server::LoadServerConfig(path);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c->storage.root, dir.path() + "/data");
  EXPECT_EQ(c->auth.tokens_file, std::filesystem::path(dir.path()).parent_path().string() + "/tokens.yaml");
  EXPECT_EQ(c->tls.cert_file, "/abs/cert.pem");
  EXPECT_EQ(c->tls.key_file, dir.path() + "/key.pem");
  EXPECT_EQ(hdmap::server::LoadServerConfig(dir.path() + "/missing.yaml").status().code(), StatusCode::kNotFound);
}

TEST(ServerConfig, ValidateCatchesValuesSetInCode) {
  hdmap::server::ServerConfig c;
  EXPECT_TRUE(hdmap::server::ValidateServerConfig(c).ok());
  c.limits.max_points_per_frame = 0;
  auto s = hdmap::server::ValidateServerConfig(c);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("limits.max_points_per_frame"), std::string::npos);
}

}  // namespace
