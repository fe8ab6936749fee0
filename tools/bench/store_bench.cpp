// hdmap-bench store: the store interfaces on each backend, side by side in one run.
//  - sqlite: the embedded default (SQLite WAL + blob files) in a temp dir.
//  - postgres: metadata in a PostgreSQL 15 server, blob files in a temp dir.
//  - postgres-s3: metadata in PostgreSQL, tile blobs in an S3 server.
// The servers are the project's throw-away ones (tools/pg-test.sh, tools/s3-test.sh: PostgreSQL
// with fsync ON here, so commits are as durable as SQLite's; Swift with s3api on local disk),
// started and stopped by this command; all on this machine's two cores, so the figures compare
// the backends, they do not size a cluster.
// Measured per backend, everything with fsync on:
//  - leases/s: --jobs queued drive-log jobs leased by 8 concurrent lessees (threads, 2 store
//    instances as 2 processes would) until the queue is empty, each job once;
//  - commits/s across tiles: 4 writers, each committing one-tile jobs on its own tiles;
//  - commits/s on one contended tile: 4 writers on the same tile with base_version
//    compare-and-swap (read the latest version, commit on it, on ABORTED read again), with the
//    aborted attempts counted;
//  - upload MB/s: one --upload-mb MB log in 1 MiB acknowledged chunks, then CommitUpload.
#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <thread>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/digest/sha256.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::bench {
namespace {

namespace fs = std::filesystem;

struct StoreFlags {
  bool json = false;
  std::vector<std::string> backends = {"sqlite", "postgres", "postgres-s3"};
  int jobs = 2000;
  int commits = 40;  // per writer
  double upload_mb = 64;
};

storage::TileWrite MakeTileWrite(const std::string& map_id, core::TileKey key, uint32_t seed) {
  core::TileConfig cfg;
  core::Tile t(key, cfg);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.5, cfg.tile_size - 0.5), z(0.0, 3.0);
  core::Points pts;
  for (int i = 0; i < 4000; ++i)
    pts.emplace_back(key.ix * cfg.tile_size + u(rng), key.iy * cfg.tile_size + u(rng), z(rng));
  t.InsertPoints(pts, "bench");
  storage::TileWrite w;
  w.key = key;
  codec::EncodeOptions o;
  o.map_id = map_id;
  o.profile = codec::Profile::kExact;
  w.exact_blob = codec::EncodeTile(t, o).value();
  o.profile = codec::Profile::kCompact;
  w.compact_blob = codec::EncodeTile(t, o).value();
  return w;
}

storage::MapInfo BenchMap() {
  storage::MapInfo m;
  m.map_id = "bench";
  m.projector_yaml =
      "projector_type: LocalCartesian\nvertical_datum: WGS84\nmap_origin:\n  latitude: 35.0\n  longitude: 139.0\n"
      "  altitude: 0.0\n";
  return m;
}

double Seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Row {
  std::string backend;
  double leases_per_s = 0, commits_per_s = 0, contended_per_s = 0, upload_mb_s = 0;
  int contended_aborts = 0;
  std::string error;
};

Status Measure(const StoreFlags& f, const storage::EmbeddedStoreConfig& base, Row* row) {
  HDMAP_ASSIGN_OR_RETURN(storage::Stores a, storage::OpenEmbeddedStore(base));
  HDMAP_ASSIGN_OR_RETURN(storage::Stores b, storage::OpenEmbeddedStore(base));
  HDMAP_RETURN_IF_ERROR(a.tiles->CreateMap(BenchMap()));

  // Leases: 8 lessees over two instances.
  for (int i = 0; i < f.jobs; ++i)
    HDMAP_RETURN_IF_ERROR(a.jobs->Enqueue("bench", "log-" + std::to_string(i), "veh").status());
  std::atomic<int> leased{0}, failures{0};
  auto t0 = std::chrono::steady_clock::now();
  {
    std::vector<std::thread> th;
    for (int t = 0; t < 8; ++t) {
      th.emplace_back([&, t] {
        storage::JobQueue& q = t % 2 == 0 ? *a.jobs : *b.jobs;
        while (true) {
          auto l = q.Lease("w" + std::to_string(t), 600000);
          if (!l.ok()) {
            ++failures;
            return;
          }
          if (!l->has_value()) return;
          ++leased;
        }
      });
    }
    for (auto& t : th) t.join();
  }
  row->leases_per_s = leased.load() / Seconds(t0);
  if (failures.load() != 0 || leased.load() != f.jobs) {
    return Status::Internal("leased " + std::to_string(leased.load()) + " of " + std::to_string(f.jobs) + " jobs, " +
                            std::to_string(failures.load()) + " lessees failed");
  }

  // Commits across tiles: 4 writers, own tiles.
  std::vector<std::vector<storage::TileWrite>> writes(4);
  for (int w = 0; w < 4; ++w) {
    for (int i = 0; i < f.commits; ++i) writes[w].push_back(MakeTileWrite("bench", {w, i}, 100 * w + i));
  }
  std::atomic<int> bad{0};
  t0 = std::chrono::steady_clock::now();
  {
    std::vector<std::thread> th;
    for (int w = 0; w < 4; ++w) {
      th.emplace_back([&, w] {
        storage::TileStore& s = w % 2 == 0 ? *a.tiles : *b.tiles;
        for (int i = 0; i < f.commits; ++i) {
          storage::JobCommit c;
          c.map_id = "bench";
          c.job_id = "spread-" + std::to_string(w) + "-" + std::to_string(i);
          c.tiles = {writes[w][i]};
          if (!s.CommitJob(c).ok()) ++bad;
        }
      });
    }
    for (auto& t : th) t.join();
  }
  row->commits_per_s = 4.0 * f.commits / Seconds(t0);
  if (bad.load() != 0) return Status::Internal(std::to_string(bad.load()) + " commits across tiles failed");

  // One contended tile: compare-and-swap on base_version.
  const core::TileKey hot{100, 100};
  {
    storage::JobCommit c;
    c.map_id = "bench";
    c.job_id = "hot-base";
    c.tiles = {MakeTileWrite("bench", hot, 1)};
    HDMAP_RETURN_IF_ERROR(a.tiles->CommitJob(c).status());
  }
  std::atomic<int> aborts{0};
  const int per_writer = std::max(1, f.commits / 2);
  t0 = std::chrono::steady_clock::now();
  {
    std::vector<std::thread> th;
    for (int w = 0; w < 4; ++w) {
      th.emplace_back([&, w] {
        storage::TileStore& s = w % 2 == 0 ? *a.tiles : *b.tiles;
        const storage::TileWrite content = MakeTileWrite("bench", hot, 1000 + w);
        for (int i = 0; i < per_writer; ++i) {
          while (true) {
            auto latest = s.GetTileInfo("bench", hot);
            if (!latest.ok()) {
              ++bad;
              return;
            }
            storage::JobCommit c;
            c.map_id = "bench";
            c.job_id = "hot-" + std::to_string(w) + "-" + std::to_string(i);
            c.tiles = {content};
            c.tiles[0].base_version = latest->version;
            auto r = s.CommitJob(c);
            if (r.ok()) break;
            if (r.status().code() != StatusCode::kAborted) {
              std::fprintf(stderr, "hdmap-bench store: contended commit: %s\n", r.status().ToString().c_str());
              ++bad;
              return;
            }
            ++aborts;
          }
        }
      });
    }
    for (auto& t : th) t.join();
  }
  row->contended_per_s = 4.0 * per_writer / Seconds(t0);
  row->contended_aborts = aborts.load();
  if (bad.load() != 0) return Status::Internal("a contended commit failed with an error other than ABORTED");
  HDMAP_ASSIGN_OR_RETURN(storage::TileVersionInfo hot_info, b.tiles->GetTileInfo("bench", hot));
  if (hot_info.version != static_cast<uint64_t>(1 + 4 * per_writer)) {
    return Status::Internal("the contended tile has version " + std::to_string(hot_info.version) + ", expected " +
                            std::to_string(1 + 4 * per_writer) + ": an update was lost");
  }

  // Upload: 1 MiB acknowledged chunks.
  const size_t bytes = static_cast<size_t>(f.upload_mb * 1e6);
  std::string log(bytes, '\0');
  std::mt19937_64 rng(7);
  for (size_t i = 0; i + 8 <= bytes; i += 8) {
    const uint64_t v = rng();
    std::memcpy(&log[i], &v, 8);
  }
  storage::UploadRequest req;
  req.log_id = "bench-log";
  req.vehicle_id = "veh";
  req.map_id = "bench";
  req.size_bytes = bytes;
  req.sha256_hex = digest::Sha256Hex(log);
  HDMAP_ASSIGN_OR_RETURN(storage::UploadInfo up, a.logs->BeginUpload(req));
  t0 = std::chrono::steady_clock::now();
  for (size_t off = 0; off < bytes; off += 1 << 20) {
    const size_t n = std::min<size_t>(1 << 20, bytes - off);
    HDMAP_RETURN_IF_ERROR(a.logs->AppendChunk(up.upload_id, off, std::string_view(log).substr(off, n)).status());
  }
  HDMAP_RETURN_IF_ERROR(a.logs->CommitUpload(up.upload_id).status());
  row->upload_mb_s = bytes / 1e6 / Seconds(t0);
  return Status::Ok();
}

int RunStore(const StoreFlags& f) {
  const std::string src = HDMAP_SOURCE_DIR;
  const std::string tag = std::to_string(::getpid());
  std::unique_ptr<ScriptServer> pg, s3;
  std::vector<Row> rows;
  for (const std::string& backend : f.backends) {
    if (backend != "sqlite" && backend != "postgres" && backend != "postgres-s3") {
      std::fprintf(stderr, "hdmap-bench store: unknown backend '%s' (sqlite, postgres, postgres-s3)\n",
                   backend.c_str());
      return 2;
    }
  }
  for (const std::string& backend : f.backends) {
    Row row;
    row.backend = backend;
    const fs::path root = fs::temp_directory_path() / ("hdmap-bench-store-" + tag + "-" + backend);
    fs::remove_all(root);
    storage::EmbeddedStoreConfig c;
    c.root = root.string();
    if (backend != "sqlite") {
      if (!pg)
        pg = std::make_unique<ScriptServer>(src + "/tools/pg-test.sh", "/tmp/hdmap-bench-pg-" + tag, "PG_FSYNC=on");
      if (!pg->ok()) {
        std::fprintf(stderr, "hdmap-bench store: cannot start PostgreSQL (tools/pg-test.sh)\n");
        return 1;
      }
      // One fresh database per backend run: the server's "hdmap" database is used once.
      c.database_url = pg->File("url");
      if (backend == "postgres-s3") {
        const std::string db = "bench_s3";
        (void)std::system(("psql -q '" + c.database_url + "' -c 'CREATE DATABASE " + db + "' >/dev/null").c_str());
        c.database_url = c.database_url.substr(0, c.database_url.rfind('/') + 1) + db;
        if (!s3) s3 = std::make_unique<ScriptServer>(src + "/tools/s3-test.sh", "/tmp/hdmap-bench-s3-" + tag);
        if (!s3->ok()) {
          std::fprintf(stderr, "hdmap-bench store: cannot start the S3 server (tools/s3-test.sh)\n");
          return 1;
        }
        c.blobs_s3.endpoint = s3->File("endpoint");
        c.blobs_s3.access_key = s3->File("access_key");
        c.blobs_s3.secret_key = s3->File("secret_key");
        c.blobs_s3.bucket = "hdmap-bench";
        c.blobs_s3.create_bucket = true;
      }
    }
    Status st = Measure(f, c, &row);
    if (!st.ok()) row.error = st.ToString();
    fs::remove_all(root);
    rows.push_back(row);
  }
  const Row& ref = rows.front();
  if (f.json) {
    nlohmann::json out = nlohmann::json::array();
    for (const Row& r : rows) {
      out.push_back({{"backend", r.backend},
                     {"leases_per_s", r.leases_per_s},
                     {"commits_per_s", r.commits_per_s},
                     {"contended_commits_per_s", r.contended_per_s},
                     {"contended_aborts", r.contended_aborts},
                     {"upload_mb_s", r.upload_mb_s},
                     {"error", r.error}});
    }
    std::printf("%s\n", out.dump().c_str());
  } else {
    std::printf("%-12s %12s %14s %18s %8s %11s   (ratio to %s)\n", "backend", "leases/s", "commits/s",
                "contended commits/s", "aborts", "upload MB/s", ref.backend.c_str());
    for (const Row& r : rows) {
      if (!r.error.empty()) {
        std::printf("%-12s FAILED: %s\n", r.backend.c_str(), r.error.c_str());
        continue;
      }
      std::printf(
          "%-12s %12.0f %14.1f %18.1f %8d %11.1f   (%.2f / %.2f / %.2f / %.2f)\n", r.backend.c_str(), r.leases_per_s,
          r.commits_per_s, r.contended_per_s, r.contended_aborts, r.upload_mb_s,
          r.leases_per_s / std::max(1e-9, ref.leases_per_s), r.commits_per_s / std::max(1e-9, ref.commits_per_s),
          r.contended_per_s / std::max(1e-9, ref.contended_per_s), r.upload_mb_s / std::max(1e-9, ref.upload_mb_s));
    }
  }
  for (const Row& r : rows) {
    if (!r.error.empty()) return 1;
  }
  return 0;
}

}  // namespace

void AddStoreBench(CLI::App& app) {
  auto f = std::make_shared<StoreFlags>();
  auto* c =
      app.add_subcommand("store", "the stores on SQLite, PostgreSQL and PostgreSQL + S3: leases, commits, uploads");
  c->add_flag("--json", f->json, "print one JSON array");
  c->add_option("--backends", f->backends,
                "sqlite postgres postgres-s3 (default: all three; the first is the baseline)");
  c->add_option("--jobs", f->jobs, "jobs queued for the lease test (default 2000)");
  c->add_option("--commits", f->commits,
                "commits per writer across tiles (default 40; half that on the contended tile)");
  c->add_option("--upload-mb", f->upload_mb, "size of the uploaded log (default 64)");
  c->callback([f] { g_exit_code = RunStore(*f); });
}

}  // namespace hdmap::bench
