// ServerConfig: the strict YAML loader (unknown keys, duplicates, types and ranges fail naming the
// key), relative paths, and the example config in deploy/ that hdmapd ships with.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include "hdmap/server/config.hpp"
#include "hdmap/workers/pipeline_settings.hpp"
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
  EXPECT_EQ(c->metrics.listen, d.metrics.listen);
  EXPECT_EQ(c->http.listen, d.http.listen);
  EXPECT_EQ(c->http.session_max_age_s, d.http.session_max_age_s);
  EXPECT_EQ(c->http.raster_cache_bytes, d.http.raster_cache_bytes);
  EXPECT_EQ(c->health_probe_ms, d.health_probe_ms);
  EXPECT_EQ(c->workers.threads, d.workers.threads);
  EXPECT_EQ(c->workers.concurrency, d.workers.concurrency);
  EXPECT_EQ(c->workers.lease_ms, d.workers.lease_ms);
  EXPECT_EQ(c->workers.heartbeat_ms, d.workers.heartbeat_ms);
  EXPECT_EQ(c->storage.backend, d.storage.backend);
  EXPECT_EQ(c->storage.database_url, d.storage.database_url);
  EXPECT_EQ(c->storage.database_connections, d.storage.database_connections);
}

// storage.s3: keys parsed, the secret from its file (never from YAML), the access key from the
// file or AWS_ACCESS_KEY_ID; a bucket without endpoint or credentials fails naming the key.
TEST(ServerConfig, S3SettingsAndCredentials) {
  hdmap::testing::TempDir dir;
  ::unsetenv("AWS_ACCESS_KEY_ID");
  ::unsetenv("AWS_SECRET_ACCESS_KEY");
  std::ofstream(dir.path() + "/s3-secret") << "s3cr3t\n";
  const std::string path = dir.path() + "/hdmap.yaml";
  std::ofstream(path) << "storage:\n  s3:\n    endpoint: http://minio:9000\n    bucket: tiles\n    prefix: hdmap/\n"
                         "    region: eu-central-1\n    path_style: false\n    create_bucket: true\n"
                         "    access_key: AKIA1\n    secret_key_file: s3-secret\n    timeout_ms: 5000\n";
  auto c = hdmap::server::LoadServerConfig(path);
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  auto sc = hdmap::server::MakeStoreConfig(*c);
  ASSERT_TRUE(sc.ok()) << sc.status().ToString();
  EXPECT_EQ(sc->blobs_s3.endpoint, "http://minio:9000");
  EXPECT_EQ(sc->blobs_s3.bucket, "tiles");
  EXPECT_EQ(sc->blobs_s3.prefix, "hdmap/");
  EXPECT_EQ(sc->blobs_s3.region, "eu-central-1");
  EXPECT_FALSE(sc->blobs_s3.path_style);
  EXPECT_TRUE(sc->blobs_s3.create_bucket);
  EXPECT_EQ(sc->blobs_s3.access_key, "AKIA1");
  EXPECT_EQ(sc->blobs_s3.secret_key, "s3cr3t");
  EXPECT_EQ(sc->blobs_s3.timeout_ms, 5000);

  auto env_only = ParseServerConfig("storage:\n  s3:\n    endpoint: http://x:1\n    bucket: tiles\n");
  ASSERT_TRUE(env_only.ok());
  auto missing = hdmap::server::MakeStoreConfig(*env_only);
  EXPECT_EQ(missing.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(missing.status().message().find("storage.s3.access_key"), std::string::npos) << missing.status().message();
  ::setenv("AWS_ACCESS_KEY_ID", "AKIA2", 1);
  ::setenv("AWS_SECRET_ACCESS_KEY", "from-env", 1);
  auto from_env = hdmap::server::MakeStoreConfig(*env_only);
  ASSERT_TRUE(from_env.ok()) << from_env.status().ToString();
  EXPECT_EQ(from_env->blobs_s3.access_key, "AKIA2");
  EXPECT_EQ(from_env->blobs_s3.secret_key, "from-env");
  ::unsetenv("AWS_ACCESS_KEY_ID");
  ::unsetenv("AWS_SECRET_ACCESS_KEY");

  EXPECT_EQ(ParseServerConfig("storage:\n  s3:\n    bucket: tiles\n").status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseServerConfig("storage:\n  s3:\n    secret_key: x\n").status().code(), StatusCode::kInvalidArgument)
      << "no secret in the YAML";
  EXPECT_EQ(ParseServerConfig("storage:\n  s3:\n    timeout_ms: 5\n").status().code(), StatusCode::kInvalidArgument);
  // Without a bucket, tile blobs stay files: no credentials needed.
  auto files = hdmap::server::MakeStoreConfig(*ParseServerConfig(""));
  ASSERT_TRUE(files.ok());
  EXPECT_TRUE(files->blobs_s3.bucket.empty());
}

// storage.backend picks the metadata store. postgres: the URL from the file's key, from a secret
// file (trimmed, relative to the config), else from HDMAP_DATABASE_URL; none of them, both keys
// at once, an unreadable or empty file fail naming the key. embedded (the default): a database
// URL is refused, and HDMAP_DATABASE_URL is not read.
TEST(ServerConfig, TheBackendKeyPicksPostgresAndItsUrlComesFromTheConfigAFileOrTheEnvironment) {
  hdmap::testing::TempDir dir;
  ::unsetenv("HDMAP_DATABASE_URL");
  auto direct = ParseServerConfig("storage:\n  backend: postgres\n  database_url: \"host=db dbname=hdmap\"\n");
  ASSERT_TRUE(direct.ok()) << direct.status().ToString();
  EXPECT_EQ(direct->storage.backend, hdmap::server::StorageBackend::kPostgres);
  EXPECT_EQ(hdmap::server::MakeStoreConfig(*direct)->database_url, "host=db dbname=hdmap");

  std::ofstream(dir.path() + "/db-url") << "  postgresql://hdmap:secret@db/hdmap\n";
  const std::string path = dir.path() + "/hdmap.yaml";
  std::ofstream(path) << "storage:\n  backend: postgres\n  database_url_file: db-url\n  database_connections: 3\n";
  auto from_file = hdmap::server::LoadServerConfig(path);
  ASSERT_TRUE(from_file.ok()) << from_file.status().ToString();
  auto sc = hdmap::server::MakeStoreConfig(*from_file);
  ASSERT_TRUE(sc.ok()) << sc.status().ToString();
  EXPECT_EQ(sc->database_url, "postgresql://hdmap:secret@db/hdmap");
  EXPECT_EQ(sc->database_connections, 3);

  auto pg_no_url = ParseServerConfig("storage:\n  backend: postgres\n");
  ASSERT_TRUE(pg_no_url.ok());
  auto unset = hdmap::server::MakeStoreConfig(*pg_no_url);
  EXPECT_EQ(unset.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(unset.status().message().find("HDMAP_DATABASE_URL"), std::string::npos) << unset.status().message();
  auto none = ParseServerConfig("");
  ASSERT_TRUE(none.ok());
  EXPECT_EQ(none->storage.backend, hdmap::server::StorageBackend::kEmbedded);
  EXPECT_EQ(hdmap::server::MakeStoreConfig(*none)->database_url, "");  // SQLite
  ::setenv("HDMAP_DATABASE_URL", "postgresql://env@db/hdmap", 1);
  EXPECT_EQ(hdmap::server::MakeStoreConfig(*pg_no_url)->database_url, "postgresql://env@db/hdmap");
  EXPECT_EQ(hdmap::server::MakeStoreConfig(*none)->database_url, "") << "embedded does not read the environment";
  EXPECT_EQ(hdmap::server::MakeStoreConfig(*direct)->database_url, "host=db dbname=hdmap");  // the file wins
  ::unsetenv("HDMAP_DATABASE_URL");

  auto embedded_url = ParseServerConfig("storage:\n  database_url: \"host=db\"\n");
  EXPECT_EQ(embedded_url.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(embedded_url.status().message().find("storage.backend: postgres"), std::string::npos);
  auto unknown = ParseServerConfig("storage:\n  backend: mysql\n");
  EXPECT_EQ(unknown.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(unknown.status().message().find("storage.backend"), std::string::npos) << unknown.status().message();
  auto both = ParseServerConfig("storage:\n  backend: postgres\n  database_url: x\n  database_url_file: /f\n");
  EXPECT_EQ(both.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(both.status().message().find("storage.database_url_file"), std::string::npos);
  auto missing = ParseServerConfig("storage:\n  backend: postgres\n  database_url_file: " + dir.path() + "/nope\n");
  ASSERT_TRUE(missing.ok());
  auto bad = hdmap::server::MakeStoreConfig(*missing);
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("storage.database_url_file"), std::string::npos);
  std::ofstream(dir.path() + "/empty") << " \n";
  auto empty = ParseServerConfig("storage:\n  backend: postgres\n  database_url_file: " + dir.path() + "/empty\n");
  ASSERT_TRUE(empty.ok());
  EXPECT_EQ(hdmap::server::MakeStoreConfig(*empty).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseServerConfig("storage:\n  database_connections: 0\n").status().code(), StatusCode::kInvalidArgument);
}

// The fleet config of deploy/compose.yaml loads; its secrets are files the stack mounts (absent
// here: resolving them fails naming the key, never printing a value).
TEST(ServerConfig, FleetFileLoadsAndReadsItsSecretsFromFiles) {
  auto c = hdmap::server::LoadServerConfig(std::string(HDMAP_SOURCE_DIR) + "/deploy/hdmap.fleet.yaml");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_EQ(c->storage.s3.bucket, "hdmap-tiles");
  EXPECT_EQ(c->storage.backend, hdmap::server::StorageBackend::kPostgres);
  EXPECT_EQ(c->storage.database_url_file, "/run/secrets/db_url");
  EXPECT_EQ(c->storage.s3.secret_key_file, "/run/secrets/s3_secret");
  EXPECT_EQ(c->workers.threads, 0);
  auto sc = hdmap::server::MakeStoreConfig(*c);
  EXPECT_EQ(sc.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(sc.status().message().find("storage.database_url_file"), std::string::npos) << sc.status().message();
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
  auto metrics = ParseServerConfig("metrics:\n  listen: 127.0.0.1:9464\n");
  ASSERT_TRUE(metrics.ok()) << metrics.status().ToString();
  EXPECT_EQ(metrics->metrics.listen, "127.0.0.1:9464");
  auto metrics_typo = ParseServerConfig("metrics:\n  listn: 127.0.0.1:9464\n");
  EXPECT_NE(metrics_typo.status().message().find("metrics.listn"), std::string::npos)
      << metrics_typo.status().ToString();
  auto http = ParseServerConfig("http:\n  listen: 127.0.0.1:8080\n  session_max_age_s: 600\n");
  ASSERT_TRUE(http.ok()) << http.status().ToString();
  EXPECT_EQ(http->http.listen, "127.0.0.1:8080");
  EXPECT_EQ(http->http.session_max_age_s, 600);
  auto short_session = ParseServerConfig("http:\n  session_max_age_s: 5\n");
  EXPECT_NE(short_session.status().message().find("http.session_max_age_s"), std::string::npos)
      << short_session.status().ToString();
  auto shared = ParseServerConfig("http:\n  listen: 0.0.0.0:9000\nmetrics:\n  listen: 0.0.0.0:9000\n");
  EXPECT_NE(shared.status().message().find("must differ from metrics.listen"), std::string::npos)
      << shared.status().ToString();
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
      {"server:\n  health_probe_ms: 10\n", "server.health_probe_ms"},
      {"limits:\n  max_points_per_frame: -3\n", "limits.max_points_per_frame"},
      {"uploads:\n  expire_after_s: 0\n", "uploads.expire_after_s"},
      {"watch:\n  poll_interval_ms: 5\n", "watch.poll_interval_ms"},
      {"storage:\n  fsync: yes please\n", "storage.fsync"},
      {"server:\n  log_level: loud\n", "server.log_level"},
      {"server:\n  listen: nowhere\n", "server.listen"},
      {"tls:\n  cert_file: a.pem\n", "tls.key_file"},
      {"limits:\n  max_chunk_bytes: 16777216\n", "limits.max_chunk_bytes"},  // > max_message - 4 KiB
      {"server: [1, 2]\n", "server"},
      {"workers:\n  concurrency: 0\n", "workers.concurrency"},
      {"workers:\n  lease_ms: 2000\n  heartbeat_ms: 1500\n", "workers.heartbeat_ms"},  // > lease / 2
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

// workers.pipeline: every setting of the table is reachable by its key, out-of-range values and
// unknown keys fail naming the key, and docs/workers.md lists every key.
TEST(ServerConfig, EveryPipelineSettingIsReachableFromYaml) {
  hdmap::workers::PipelineConfig defaults;
  const auto table = hdmap::workers::PipelineSettings(&defaults);
  ASSERT_GT(table.size(), 80u);
  size_t refused = 0;
  for (const auto& s : table) {
    // A value inside the range that differs from the default (the range's midpoint, rounded for
    // integers; the other value for flags).
    double v = 0;
    const bool flag = std::holds_alternative<bool*>(s.field);
    if (flag) {
      v = s.ValueText() == "true" ? 0 : 1;
    } else {
      const bool integer = !std::holds_alternative<double*>(s.field);
      v = 0.5 * (s.min + std::min(s.max, s.min + 100.0));
      if (integer) v = std::floor(v);
      std::ostringstream o;
      o << v;
      if (s.ValueText() == o.str()) v = integer ? v + 1 : 0.5 * (v + s.max);
      if (v > s.max) v = s.min;
    }
    std::string yaml = "workers:\n  pipeline:\n";
    const size_t dot = s.key.find('.');
    std::ostringstream vt;
    vt.precision(17);
    vt << v;
    const std::string text = flag ? (v != 0 ? "true" : "false") : vt.str();
    if (dot == std::string::npos) {
      yaml += "    " + s.key + ": " + text + "\n";
    } else {
      yaml += "    " + s.key.substr(0, dot) + ":\n      " + s.key.substr(dot + 1) + ": " + text + "\n";
    }
    auto c = ParseServerConfig(yaml);
    if (!c.ok()) {
      // A few values only make sense with others (PipelineConfig::Validate): the error names the section.
      EXPECT_NE(c.status().message().find("workers.pipeline"), std::string::npos)
          << s.key << ": " << c.status().ToString();
      std::printf("[pipeline settings] %s: %s\n", s.key.c_str(), c.status().ToString().c_str());
      ++refused;
      continue;
    }
    hdmap::workers::PipelineConfig loaded = c->workers.pipeline;
    const auto lt = hdmap::workers::PipelineSettings(&loaded);
    const auto it = std::find_if(lt.begin(), lt.end(), [&](const auto& x) { return x.key == s.key; });
    ASSERT_NE(it, lt.end());
    EXPECT_NE(it->ValueText(), s.ValueText()) << s.key << " was not set by " << yaml;
  }
  EXPECT_LE(refused, 4u) << "most settings must be settable alone";
  // Out of range, wrong type, unknown keys: errors naming the full key.
  auto far = ParseServerConfig("workers:\n  pipeline:\n    registration:\n      max_correction_m: 1000\n");
  ASSERT_FALSE(far.ok());
  EXPECT_NE(far.status().message().find("workers.pipeline.registration.max_correction_m"), std::string::npos)
      << far.status().ToString();
  auto frac = ParseServerConfig("workers:\n  pipeline:\n    registration:\n      bootstrap_steps: 1.5\n");
  ASSERT_FALSE(frac.ok());
  EXPECT_NE(frac.status().message().find("integer"), std::string::npos) << frac.status().ToString();
  auto word = ParseServerConfig("workers:\n  pipeline:\n    change:\n      max_range_m: far\n");
  ASSERT_FALSE(word.ok());
  EXPECT_NE(word.status().message().find("workers.pipeline.change.max_range_m"), std::string::npos);
  auto unknown = ParseServerConfig("workers:\n  pipeline:\n    change:\n      max_range: 40\n");
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("unknown key"), std::string::npos) << unknown.status().ToString();
  auto section = ParseServerConfig("workers:\n  pipeline:\n    changes: {}\n");
  EXPECT_FALSE(section.ok());
  // A cross-field rule of the core configs, caught at load.
  auto cross = ParseServerConfig("workers:\n  pipeline:\n    registration:\n      min_range_m: 90\n");
  ASSERT_FALSE(cross.ok());
  EXPECT_NE(cross.status().message().find("workers.pipeline"), std::string::npos) << cross.status().ToString();
  // Two settings at once reach their fields.
  auto two = ParseServerConfig(
      "workers:\n  pipeline:\n    work_voxel_m: 0.2\n    change:\n      max_range_m: 60\n"
      "    cluster:\n      min_support_looks: 5\n");
  ASSERT_TRUE(two.ok()) << two.status().ToString();
  EXPECT_EQ(two->workers.pipeline.work_voxel_m, 0.2);
  EXPECT_EQ(two->workers.pipeline.change.max_range_m, 60.0);
  EXPECT_EQ(two->workers.pipeline.cluster.min_support_looks, 5.0);

  std::ifstream in(std::string(HDMAP_SOURCE_DIR) + "/docs/workers.md");
  const std::string docs((std::istreambuf_iterator<char>(in)), {});
  for (const auto& s : table)
    EXPECT_NE(docs.find("`" + s.key + "`"), std::string::npos) << s.key << " is not in docs/workers.md";
}
