// hdmap-bench service: the map service under load, on loopback, with the project's own client.
//  - Tile fetch: an in-process hdmapd (embedded store in a temp dir, fsync on, token auth on)
//    serves GetTile (compact profile) of ~--tile-kb KB tiles to 1, 16 and 64 concurrent clients
//    (one channel each, one call in flight each), each level bounded by --requests calls and
//    --seconds. Reported: tiles/s, p50 and p99 latency (ms), tile bytes. --cache-mb 0 measures the
//    uncached path (every call reads SQLite and the blob file and checks its hash).
//  - --backends sqlite postgres-s3: the same run over the embedded store and over PostgreSQL
//    (fsync on) + tile blobs in S3 (Swift), side by side, with the fetch ratios.
//  - Upload: one drive log of ~--upload-mb MB through UploadDriveLog (4 MiB chunks, 32 MiB in
//    flight) into the durable store (every acknowledged chunk fsync'd); MB/s excludes the
//    client's SHA-256 pass over the file.
// Server and clients share the machine's cores, so these are end-to-end loopback figures.
#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/client/map_client.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/server/auth.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/storage/log/log_writer.hpp"

namespace hdmap::bench {
namespace {

namespace fs = std::filesystem;
namespace v1 = hdmap::v1;

struct ServiceFlags {
  bool json = false;
  int tiles = 32;
  double tile_kb = 100;
  int requests = 10000;
  double seconds = 5.0;
  double upload_mb = 64;
  uint64_t cache_mb = 256;
  std::vector<int> clients = {1, 16, 64};
  std::vector<std::string> backends = {"sqlite"};
};

double Percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(p * static_cast<double>(v.size() - 1) + 0.5));
  return v[i];
}

// A tile whose compact blob is about `target` bytes: a dense 3-D block of points (a building-like
// volume) so that most 1 m and 2 m voxels hold enough points to be sent.
core::Tile DenseTile(core::TileKey key, const core::TileConfig& cfg, size_t points, uint32_t seed) {
  core::Tile tile(key, cfg);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.01, cfg.tile_size - 0.01), h(0.0, 12.0);
  core::Points pts;
  pts.reserve(points);
  for (size_t i = 0; i < points; ++i)
    pts.emplace_back(key.ix * cfg.tile_size + u(rng), key.iy * cfg.tile_size + u(rng), h(rng));
  tile.InsertPoints(pts, "bench");
  return tile;
}

// One backend's run; its figures go to `out` (and to stdout without --json, each line prefixed
// with the backend).
int RunServiceOn(const ServiceFlags& f, const std::string& backend, nlohmann::json* out) {
  const ScratchDir scratch("hdmap-bench-service");
  const fs::path& dir = scratch.path();
  const std::string reader_token = "bench-reader", vehicle_token = "bench-vehicle", admin_token = "bench-admin";
  {
    std::ofstream t(dir / "tokens.yaml");
    t << "tokens:\n  - {name: r, role: reader, sha256: " << server::Sha256Hex(reader_token) << "}\n"
      << "  - {name: v, role: vehicle, vehicle_id: bench-car, sha256: " << server::Sha256Hex(vehicle_token) << "}\n"
      << "  - {name: a, role: admin, sha256: " << server::Sha256Hex(admin_token) << "}\n";
  }
  server::ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.storage.root = (dir / "store").string();
  config.storage.fsync = true;
  config.auth.tokens_file = (dir / "tokens.yaml").string();
  config.log_level = "error";
  config.worker_threads = 8;
  config.tile_cache_bytes = f.cache_mb << 20;
  std::unique_ptr<ScriptServer> pg, s3;
  if (backend == "postgres-s3") {
    const std::string src = HDMAP_SOURCE_DIR, tag = std::to_string(::getpid());
    pg = std::make_unique<ScriptServer>(src + "/tools/pg-test.sh", "/tmp/hdmap-bench-svc-pg-" + tag, "PG_FSYNC=on");
    s3 = std::make_unique<ScriptServer>(src + "/tools/s3-test.sh", "/tmp/hdmap-bench-svc-s3-" + tag);
    if (!pg->ok() || !s3->ok()) {
      std::fprintf(stderr, "hdmap-bench service: cannot start PostgreSQL or the S3 server (tools/*-test.sh)\n");
      return 1;
    }
    config.storage.backend = server::StorageBackend::kPostgres;
    config.storage.database_url = pg->File("url");
    config.storage.s3.endpoint = s3->File("endpoint");
    config.storage.s3.bucket = "hdmap-bench";
    config.storage.s3.create_bucket = true;
    config.storage.s3.access_key = s3->File("access_key");
    const std::string secret = (dir / "s3-secret").string();
    std::ofstream(secret) << s3->File("secret_key") << "\n";
    config.storage.s3.secret_key_file = secret;
  } else if (backend != "sqlite") {
    std::fprintf(stderr, "hdmap-bench service: unknown backend '%s' (sqlite, postgres-s3)\n", backend.c_str());
    return 2;
  }
  auto server = server::MapServer::Start(config);
  if (!server.ok()) {
    std::fprintf(stderr, "hdmap-bench service: %s\n", server.status().ToString().c_str());
    return 1;
  }
  const std::string addr = "127.0.0.1:" + std::to_string((*server)->port());
  client::ClientConfig acfg;
  acfg.token = admin_token;
  auto admin = client::MapClient::Connect(addr, acfg);
  v1::CreateMapRequest cm;
  cm.set_map_id("bench");
  cm.mutable_projection()->set_projector_type(v1::PROJECTOR_LOCAL_CARTESIAN_UTM);
  cm.mutable_projection()->set_origin_latitude_deg(35.68);
  cm.mutable_projection()->set_origin_longitude_deg(139.76);
  if (auto m = admin->CreateMap(cm); !m.ok()) {
    std::fprintf(stderr, "hdmap-bench service: %s\n", m.status().ToString().c_str());
    return 1;
  }
  // Tiles of about tile_kb KB compact: calibrate the point count on one tile.
  const core::TileConfig tc;  // 64 m, 2 m + 1 m layers (the map's default layout)
  const size_t target = static_cast<size_t>(f.tile_kb * 1000);
  size_t points = 100000;
  codec::EncodeOptions co;
  co.profile = codec::Profile::kCompact;
  co.map_id = "bench";
  for (int it = 0; it < 6; ++it) {
    auto blob = codec::EncodeTile(DenseTile({0, 0}, tc, points, 1), co);
    if (!blob.ok()) return 1;
    const double ratio = static_cast<double>(target) / static_cast<double>(blob->size());
    if (std::abs(ratio - 1.0) < 0.05) break;
    points = static_cast<size_t>(static_cast<double>(points) * std::clamp(ratio, 0.3, 3.0));
  }
  std::vector<std::string> blobs;
  codec::EncodeOptions eo;
  eo.profile = codec::Profile::kExact;
  eo.map_id = "bench";
  for (int i = 0; i < f.tiles; ++i) {
    blobs.push_back(*codec::EncodeTile(DenseTile({i % 8, i / 8}, tc, points, 100 + i), eo));
  }
  auto imp = admin->ImportBaseMap("bench", "bench-base", false, blobs);
  if (!imp.ok()) {
    std::fprintf(stderr, "hdmap-bench service: import: %s\n", imp.status().ToString().c_str());
    return 1;
  }
  v1::ListTilesRequest lt;
  lt.set_map_id("bench");
  auto listed = admin->ListTiles(lt);
  uint64_t tile_bytes = 0;
  for (const auto& t : listed->tiles()) tile_bytes += t.compact_bytes();
  tile_bytes /= std::max(1, listed->tiles_size());

  nlohmann::json fetch = nlohmann::json::array();
  for (int n : f.clients) {
    std::vector<std::unique_ptr<client::MapClient>> clients;
    client::ClientConfig rc;
    rc.token = reader_token;
    for (int i = 0; i < n; ++i) clients.push_back(client::MapClient::Connect(addr, rc));
    // Warm-up: every channel connects and fetches once.
    for (auto& c : clients) {
      v1::GetTileRequest g;
      g.set_map_id("bench");
      (void)c->GetTile(g);
    }
    std::atomic<int> issued{0};
    std::atomic<bool> failed{false};
    std::vector<std::vector<double>> lat(n);
    const auto t0 = std::chrono::steady_clock::now();
    const auto deadline = t0 + std::chrono::duration<double>(f.seconds);
    std::vector<std::thread> threads;
    for (int i = 0; i < n; ++i) {
      threads.emplace_back([&, i] {
        std::mt19937 rng(i + 1);
        std::uniform_int_distribution<int> pick(0, f.tiles - 1);
        while (issued.fetch_add(1) < f.requests && std::chrono::steady_clock::now() < deadline) {
          const int k = pick(rng);
          v1::GetTileRequest g;
          g.set_map_id("bench");
          g.mutable_key()->set_ix(k % 8);
          g.mutable_key()->set_iy(k / 8);
          const auto s = std::chrono::steady_clock::now();
          auto r = clients[i]->GetTile(g);
          lat[i].push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - s).count());
          if (!r.ok()) failed.store(true);
        }
      });
    }
    for (auto& t : threads) t.join();
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::vector<double> all;
    for (auto& v : lat) all.insert(all.end(), v.begin(), v.end());
    if (failed.load()) std::fprintf(stderr, "hdmap-bench service: some GetTile calls failed\n");
    fetch.push_back({{"backend", backend},
                     {"clients", n},
                     {"tiles_per_s", static_cast<double>(all.size()) / secs},
                     {"p50_ms", Percentile(all, 0.50)},
                     {"p99_ms", Percentile(all, 0.99)},
                     {"tile_bytes", tile_bytes},
                     {"requests", all.size()}});
    if (!f.json) {
      std::printf("%-11s fetch %2d clients: %8.0f tiles/s  p50 %6.2f ms  p99 %6.2f ms  (%zu calls, %llu B tiles)\n",
                  backend.c_str(), n, static_cast<double>(all.size()) / secs, Percentile(all, 0.5),
                  Percentile(all, 0.99), all.size(), static_cast<unsigned long long>(tile_bytes));
    }
  }

  // Upload: a synthetic drive log of ~upload_mb MB (frames of 100k points, 1.6 MB each).
  const std::string log = (dir / "bench.hdlog").string();
  {
    storage::LogWriterConfig wc;
    wc.sync = false;
    auto w = storage::LogWriter::Open(log, wc);
    if (!w.ok()) return 1;
    v1::DriveLogHeader h;
    h.set_format_version(1);
    h.set_log_id("bench-log");
    h.set_vehicle_id("bench-car");
    h.set_map_id("bench");
    h.set_start_time_ns(1700000000LL * 1000000000LL);
    auto* s = h.add_sensors();
    s->set_id("lidar");
    for (double v : {1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.})
      s->mutable_t_vehicle_sensor()->add_m(v);
    (void)(*w)->WriteHeader(h);
    const size_t kPoints = 100000;
    const int frames = std::max(1, static_cast<int>(f.upload_mb * 1e6 / (kPoints * 16.0)));
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-60.f, 60.f);
    storage::LidarScan scan;
    for (size_t i = 0; i < kPoints; ++i) {
      scan.xyz.emplace_back(u(rng), u(rng), u(rng) * 0.05f);
      scan.intensity.push_back(static_cast<float>(i % 256));
    }
    for (int i = 0; i < frames; ++i) {
      v1::DriveLogFrame fr;
      fr.set_sensor_id("lidar");
      fr.set_index(static_cast<uint64_t>(i));
      fr.set_timestamp_ns(h.start_time_ns() + i * 100000000LL);
      (void)storage::PackLidarScan(scan, fr.mutable_points());
      (void)(*w)->WriteFrame(fr);
    }
    if (!(*w)->Close().ok()) return 1;
  }
  client::ClientConfig vc;
  vc.token = vehicle_token;
  auto vehicle = client::MapClient::Connect(addr, vc);
  auto up = vehicle->UploadLog(log);
  if (!up.ok()) {
    std::fprintf(stderr, "hdmap-bench service: upload: %s\n", up.status().ToString().c_str());
    return 1;
  }
  (*server)->Shutdown();
  *out = nlohmann::json({{"backend", backend},
                         {"fetch", fetch},
                         {"upload_mb_s", up->mb_per_s},
                         {"upload_bytes", up->bytes},
                         {"upload_seconds", up->seconds}});
  if (!f.json) {
    std::printf("%-11s upload: %.1f MB in %.2f s = %.1f MB/s (fsync per acknowledged chunk)\n", backend.c_str(),
                up->bytes / 1e6, up->seconds, up->mb_per_s);
  }
  return 0;
}

// Every backend in turn (one JSON object for one backend, an array for several); without --json,
// the fetch throughput of each backend as a ratio to the first's.
int RunService(const ServiceFlags& f) {
  std::vector<nlohmann::json> runs;
  for (const std::string& b : f.backends) {
    nlohmann::json out;
    if (int rc = RunServiceOn(f, b, &out); rc != 0) return rc;
    runs.push_back(std::move(out));
  }
  if (f.json) {
    std::printf("%s\n", (runs.size() == 1 ? runs.front() : nlohmann::json(runs)).dump().c_str());
    return 0;
  }
  for (size_t r = 1; r < runs.size(); ++r) {
    for (size_t i = 0; i < runs[r]["fetch"].size() && i < runs[0]["fetch"].size(); ++i) {
      const auto& a = runs[0]["fetch"][i];
      const auto& b = runs[r]["fetch"][i];
      std::printf("%s / %s fetch at %d clients: %.2f\n", runs[r]["backend"].get<std::string>().c_str(),
                  runs[0]["backend"].get<std::string>().c_str(), b["clients"].get<int>(),
                  b["tiles_per_s"].get<double>() / std::max(1e-9, a["tiles_per_s"].get<double>()));
    }
  }
  return 0;
}

}  // namespace

void AddServiceBench(CLI::App& app) {
  auto f = std::make_shared<ServiceFlags>();
  auto* c = app.add_subcommand("service", "hdmapd on loopback: tile fetch latency/throughput and upload MB/s");
  c->add_flag("--json", f->json, "print one JSON object");
  c->add_option("--tiles", f->tiles, "tiles in the map (default 32)");
  c->add_option("--tile-kb", f->tile_kb, "target compact tile size in KB (default 100)");
  c->add_option("--requests", f->requests, "GetTile calls per concurrency level (default 10000)");
  c->add_option("--seconds", f->seconds, "time bound per concurrency level (default 5)");
  c->add_option("--upload-mb", f->upload_mb, "size of the uploaded drive log (default 64)");
  c->add_option("--clients", f->clients, "concurrency levels (default 1 16 64)");
  c->add_option("--cache-mb", f->cache_mb, "server tile blob cache (server.tile_cache_bytes), 0 = off (default 256)");
  c->add_option("--backends", f->backends,
                "sqlite (default) and/or postgres-s3 (PostgreSQL + Swift's S3, started by tools/*-test.sh)");
  c->callback([f] { g_exit_code = RunService(*f); });
}

}  // namespace hdmap::bench
