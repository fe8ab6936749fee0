// store_measure: timings of the embedded store on this machine's disk (fsync on), printed as
// JSON lines. Not a test: numbers for docs/storage.md until hdmap-bench grows a storage section.
//
//   store_measure [DIR]   (default: a fresh directory under $TMPDIR or /tmp, removed afterwards)
//
// Measures: CommitJob latency (1 and 16 tiles), AppendChunk throughput by chunk size with
// CommitUpload (SHA-256 re-read) time, tile read throughput (GetTileInfo + ReadTileBlob) with
// 1 and 4 threads, for read_connections = 4 (pool) and 0 (one mutex-guarded connection).
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <thread>

#include "store_fixtures.hpp"

using namespace hdmap;                    // NOLINT(google-build-using-namespace)
using namespace hdmap::storage;           // NOLINT(google-build-using-namespace)
using namespace hdmap::storage::testing;  // NOLINT(google-build-using-namespace)
using Clock = std::chrono::steady_clock;

namespace {

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

double Percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(p * static_cast<double>(v.size() - 1))];
}

// A denser tile than the unit tests' (~30k points), closer to a real one.
TileWrite BigWrite(core::TileKey key, unsigned seed) {
  core::Tile t(key, {});
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.5, 63.5), uz(0.0, 6.0);
  std::normal_distribution<double> n(0.0, 0.03);
  core::Points pts;
  const double x0 = key.ix * 64.0, y0 = key.iy * 64.0;
  for (int i = 0; i < 20000; ++i) pts.emplace_back(x0 + u(rng), y0 + u(rng), n(rng));
  for (int w = 0; w < 4; ++w) {
    const double y = y0 + 8 + 14 * w;
    for (int i = 0; i < 2500; ++i) pts.emplace_back(x0 + u(rng), y + n(rng), uz(rng));
  }
  t.InsertPoints(pts, "job-m");
  for (int i = 0; i < 20000; ++i) {
    (void)t.AddEvidence(
        core::VoxelKey(static_cast<int>((x0 + u(rng)) / 0.5), static_cast<int>((y0 + u(rng)) / 0.5), i % 12),
        {static_cast<uint32_t>(1 + i % 7), static_cast<uint32_t>(i % 3), 1'700'000'000'000'000'000LL});
  }
  TileWrite w;
  w.key = key;
  w.exact_blob = EncodeOrDie(t, codec::Profile::kExact, "m1");
  w.compact_blob = EncodeOrDie(t, codec::Profile::kCompact, "m1");
  return w;
}

Stores Open(const std::string& root, int read_connections) {
  EmbeddedStoreConfig c;
  c.root = root;
  c.read_connections = read_connections;
  auto s = OpenEmbeddedStore(c);
  if (!s.ok()) {
    std::fprintf(stderr, "open: %s\n", s.status().ToString().c_str());
    std::exit(1);
  }
  return *s;
}

}  // namespace

int main(int argc, char** argv) {
  const bool own_dir = argc < 2;
  const char* tmp = std::getenv("TMPDIR");
  const std::string root = own_dir
                               ? std::string(tmp ? tmp : "/tmp") + "/hdmap-store-measure-" + std::to_string(::getpid())
                               : std::string(argv[1]);
  std::filesystem::create_directories(root);

  // ---- CommitJob latency
  std::vector<TileWrite> tiles;
  for (int i = 0; i < 16; ++i) tiles.push_back(BigWrite({i % 4, i / 4}, 1 + i));
  std::printf("{\"tile_exact_bytes\": %zu, \"tile_compact_bytes\": %zu}\n", tiles[0].exact_blob.size(),
              tiles[0].compact_blob.size());
  {
    Stores s = Open(root + "/commit", 4);
    (void)s.tiles->CreateMap(TestMap("m1"));
    for (int n : {1, 16}) {
      std::vector<double> ms;
      for (int rep = 0; rep < 12; ++rep) {
        // New content each time (no blob reuse): re-key nothing, vary the job and one tile's seed.
        JobCommit c{"m1", "job-" + std::to_string(n) + "-" + std::to_string(rep), {}, std::nullopt, std::nullopt};
        for (int i = 0; i < n; ++i) c.tiles.push_back(BigWrite(tiles[i].key, 1000 * n + 100 * rep + i));
        const auto t0 = Clock::now();
        auto v = s.tiles->CommitJob(c);
        ms.push_back(Ms(Clock::now() - t0));
        if (!v.ok()) {
          std::fprintf(stderr, "commit: %s\n", v.status().ToString().c_str());
          return 1;
        }
      }
      std::printf("{\"commit_tiles\": %d, \"commit_ms_p50\": %.1f, \"commit_ms_max\": %.1f}\n", n, Percentile(ms, 0.5),
                  Percentile(ms, 1.0));
    }
  }

  // ---- upload throughput
  {
    Stores s = Open(root + "/upload", 4);
    (void)s.tiles->CreateMap(TestMap("m1"));
    const std::string log = LogBytes(64u << 20, 7);
    const std::string sha = Sha256Of(log);
    for (size_t chunk : {size_t{256} << 10, size_t{1} << 20, size_t{4} << 20}) {
      UploadRequest r{"log-" + std::to_string(chunk), "veh-1", "m1", log.size(), sha};
      auto up = s.logs->BeginUpload(r);
      if (!up.ok()) return 1;
      const auto t0 = Clock::now();
      for (uint64_t off = 0; off < log.size(); off += chunk) {
        auto a = s.logs->AppendChunk(up->upload_id, off, std::string_view(log).substr(off, chunk));
        if (!a.ok()) {
          std::fprintf(stderr, "append: %s\n", a.status().ToString().c_str());
          return 1;
        }
      }
      const double append_ms = Ms(Clock::now() - t0);
      const auto t1 = Clock::now();
      auto c = s.logs->CommitUpload(up->upload_id);
      const double commit_ms = Ms(Clock::now() - t1);
      if (!c.ok()) return 1;
      std::printf(
          "{\"chunk_bytes\": %zu, \"append_mb_s\": %.1f, \"append_ms_per_chunk\": %.2f, "
          "\"commit_upload_ms_64mib\": %.1f}\n",
          chunk, static_cast<double>(log.size()) / 1e6 / (append_ms / 1000.0),
          append_ms / static_cast<double>(log.size() / chunk), commit_ms);
    }
  }

  // ---- tile reads: pool of reader connections vs one mutex-guarded connection
  {
    {
      Stores s = Open(root + "/read", 4);
      (void)s.tiles->CreateMap(TestMap("m1"));
      (void)s.tiles->CommitJob({"m1", "job-r", tiles, std::nullopt, std::nullopt});
    }
    for (int conns : {4, 0}) {
      Stores s = Open(root + "/read", conns);
      for (const auto& [threads, with_blob] : {std::pair{1, false}, {1, true}, {4, false}, {4, true}}) {
        std::atomic<long> reads{0};
        std::atomic<bool> stop{false};
        std::vector<std::thread> pool;
        for (int t = 0; t < threads; ++t) {
          pool.emplace_back([&, t] {
            int i = t;
            while (!stop.load()) {
              const core::TileKey k = tiles[i++ % tiles.size()].key;
              auto info = s.tiles->GetTileInfo("m1", k);
              if (!info.ok()) std::abort();
              if (with_blob && !s.tiles->ReadTileBlob("m1", k, info->version, 2).ok()) std::abort();
              ++reads;
            }
          });
        }
        std::this_thread::sleep_for(std::chrono::seconds(2));
        stop = true;
        for (auto& th : pool) th.join();
        std::printf("{\"read_connections\": %d, \"threads\": %d, \"what\": \"%s\", \"per_s\": %.0f}\n", conns, threads,
                    with_blob ? "GetTileInfo+ReadTileBlob(compact)" : "GetTileInfo",
                    static_cast<double>(reads.load()) / 2.0);
      }
    }
  }
  if (own_dir) std::filesystem::remove_all(root);
  return 0;
}
