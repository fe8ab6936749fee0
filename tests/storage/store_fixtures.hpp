// Fixtures for the embedded-store tests, free of gtest so the crash-test child process can use
// them too: real codec tiles, a hooked file layer (records every call, injects a full disk), a
// settable clock, deterministic upload bytes.
#pragma once

#include <openssl/evp.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <functional>
#include <memory>
#include <mutex>
#include <random>
#include <string>
#include <vector>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/storage/file_system.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::storage::testing {

/// prefix + decimal n (spelled out: g++ 12 warns falsely on `"w" + std::to_string(n)`, -Wrestrict).
inline std::string Num(const char* prefix, long long n) {
  std::string s(prefix);
  s += std::to_string(n);
  return s;
}

inline MapInfo TestMap(const std::string& id) {
  MapInfo m;
  m.map_id = id;
  m.projector_yaml =
      "projector_type: LocalCartesian\nvertical_datum: WGS84\nmap_origin:\n  latitude: 35.0\n"
      "  longitude: 139.0\n  altitude: 0.0\n";
  return m;
}

/// A tile with deterministic content depending on `seed`: a ground plane and a wall of points
/// inside the tile's square, plus some evidence cells.
inline core::Tile MakeTile(core::TileKey key, unsigned seed, const core::TileConfig& config = {}) {
  core::Tile t(key, config);
  std::mt19937 rng(seed * 7919u + 13u);
  const double s = config.tile_size;
  const double x0 = key.ix * s, y0 = key.iy * s;
  std::uniform_real_distribution<double> u(0.5, s - 0.5), uz(0.0, 4.0);
  std::normal_distribution<double> n(0.0, 0.02);
  core::Points pts;
  for (int i = 0; i < 400; ++i) pts.emplace_back(x0 + u(rng), y0 + u(rng), n(rng));  // ground
  const double wall_y = y0 + 5.0 + (seed % 40);
  for (int i = 0; i < 300; ++i) pts.emplace_back(x0 + u(rng), wall_y + n(rng), uz(rng));  // a wall
  t.InsertPoints(pts, "job-seed-" + std::to_string(seed));
  const double er = config.evidence_resolution;
  for (int i = 0; i < 50; ++i) {
    const core::VoxelKey vk(static_cast<int>(std::floor((x0 + u(rng)) / er)),
                            static_cast<int>(std::floor((y0 + u(rng)) / er)), static_cast<int>(i % 4));
    (void)t.AddEvidence(
        vk, {static_cast<uint32_t>(1 + i % 5), static_cast<uint32_t>(i % 3), 1'700'000'000'000'000'000LL + i});
  }
  return t;
}

/// Encoding a tile built by MakeTile cannot fail (valid config, short map id): a failure is a
/// broken fixture, so it aborts.
inline std::string EncodeOrDie(const core::Tile& t, codec::Profile p, const std::string& map_id) {
  codec::EncodeOptions o;
  o.profile = p;
  o.map_id = map_id;
  auto r = codec::EncodeTile(t, o);
  HDMAP_CHECK(r.ok());
  return *r;
}

inline TileWrite MakeWrite(const std::string& map_id, core::TileKey key, unsigned seed,
                           const core::TileConfig& config = {}) {
  const core::Tile t = MakeTile(key, seed, config);
  TileWrite w;
  w.key = key;
  w.exact_blob = EncodeOrDie(t, codec::Profile::kExact, map_id);
  w.compact_blob = EncodeOrDie(t, codec::Profile::kCompact, map_id);
  return w;
}

inline TileWrite DeleteWrite(core::TileKey key) {
  TileWrite w;
  w.key = key;
  w.deleted = true;
  return w;
}

/// A settable clock shared with the store (ns since the epoch).
struct FakeClock {
  std::shared_ptr<std::atomic<int64_t>> now = std::make_shared<std::atomic<int64_t>>(1'750'000'000'000'000'000LL);
  std::function<int64_t()> Fn() const {
    auto n = now;
    return [n] { return n->load(); };
  }
  void AdvanceMs(int64_t ms) { now->fetch_add(ms * 1'000'000); }
};

/// One call through the file layer, recorded after it completed.
struct FsEvent {
  std::string op;    ///< "open", "append", "sync", "close", "syncdir", "rename", "remove", "truncate", "mkdir"
  std::string path;  ///< the file (or the directory for syncdir/mkdir; the source for rename)
  std::string to;    ///< rename target
  uint64_t bytes = 0;
  bool ok = true;
};

inline FsEvent Ev(std::string op, std::string path, std::string to = {}, uint64_t bytes = 0) {
  FsEvent e;
  e.op = std::move(op);
  e.path = std::move(path);
  e.to = std::move(to);
  e.bytes = bytes;
  return e;
}

/// The POSIX file layer with a recorder and fault injection. `hook` runs before (after = false)
/// and after (after = true) every mutating call, possibly from several threads at once (a
/// commit writes its blobs in parallel); the crash test raises SIGKILL from it.
class HookedFs : public FileSystem {
 public:
  std::function<void(const FsEvent&, bool after)> hook;
  /// Bytes that may still be appended (-1: unlimited). An append that does not fit writes what
  /// fits, then fails with RESOURCE_EXHAUSTED (ENOSPC), as write(2) does on a full disk.
  std::atomic<int64_t> space_left{-1};
  /// The next N syncs fail with RESOURCE_EXHAUSTED (delayed allocation reports ENOSPC there).
  std::atomic<int> fail_syncs{0};

  std::vector<FsEvent> Events() {
    std::lock_guard<std::mutex> l(mu_);
    return events_;
  }
  void Clear() {
    std::lock_guard<std::mutex> l(mu_);
    events_.clear();
  }

  Result<std::unique_ptr<WritableFile>> OpenWritable(const std::string& path, OpenMode mode) override {
    FsEvent e = Ev("open", path, "", static_cast<uint64_t>(mode));
    Before(e);
    auto f = posix_->OpenWritable(path, mode);
    After(e, f.status());
    if (!f.ok()) return f.status();
    return std::unique_ptr<WritableFile>(new File(this, std::move(f).value()));
  }
  Status SyncDir(const std::string& dir) override {
    return Do(Ev("syncdir", dir), [&] { return posix_->SyncDir(dir); });
  }
  Status Rename(const std::string& from, const std::string& to) override {
    return Do(Ev("rename", from, to), [&] { return posix_->Rename(from, to); });
  }
  Status Remove(const std::string& path) override {
    return Do(Ev("remove", path), [&] { return posix_->Remove(path); });
  }
  Status Touch(const std::string& path) override {
    return Do(Ev("touch", path), [&] { return posix_->Touch(path); });
  }
  Status Truncate(const std::string& path, uint64_t size) override {
    return Do(Ev("truncate", path, "", size), [&] { return posix_->Truncate(path, size); });
  }
  Status CreateDir(const std::string& path) override { return posix_->CreateDir(path); }
  Result<uint64_t> FileSize(const std::string& path) override { return posix_->FileSize(path); }
  Result<std::string> ReadRange(const std::string& path, uint64_t offset, uint64_t length) override {
    return posix_->ReadRange(path, offset, length);
  }
  Result<std::string> ReadFile(const std::string& path, uint64_t max_bytes) override {
    return posix_->ReadFile(path, max_bytes);
  }
  Result<std::vector<DirEntry>> ListDir(const std::string& dir) override { return posix_->ListDir(dir); }

 private:
  class File : public WritableFile {
   public:
    File(HookedFs* fs, std::unique_ptr<WritableFile> f) : fs_(fs), f_(std::move(f)) {}
    Status Append(std::string_view data) override {
      return fs_->Do(Ev("append", f_->path(), "", data.size()), [&]() -> Status {
        size_t fits = data.size();
        {
          std::lock_guard<std::mutex> l(fs_->space_mu_);  // appends run in parallel in a commit
          const int64_t left = fs_->space_left.load();
          if (left >= 0) {
            fits = std::min<size_t>(fits, static_cast<size_t>(left));
            fs_->space_left = left - static_cast<int64_t>(fits);
          }
        }
        HDMAP_RETURN_IF_ERROR(f_->Append(data.substr(0, fits)));
        if (fits < data.size()) {
          return Status::ResourceExhausted("write(" + f_->path() + "): No space left on device (injected)");
        }
        return Status::Ok();
      });
    }
    Status Sync() override {
      return fs_->Do(Ev("sync", f_->path()), [&]() -> Status {
        int pending = fs_->fail_syncs.load();
        while (pending > 0 && !fs_->fail_syncs.compare_exchange_weak(pending, pending - 1)) {
        }
        if (pending > 0) {
          return Status::ResourceExhausted("fdatasync(" + f_->path() + "): No space left on device (injected)");
        }
        return f_->Sync();
      });
    }
    Status Close() override {
      return fs_->Do(Ev("close", f_->path()), [&] { return f_->Close(); });
    }
    const std::string& path() const override { return f_->path(); }

   private:
    HookedFs* fs_;
    std::unique_ptr<WritableFile> f_;
  };

  void Before(const FsEvent& e) {
    if (hook) hook(e, false);
  }
  void After(FsEvent e, const Status& s) {
    e.ok = s.ok();
    {
      std::lock_guard<std::mutex> l(mu_);
      events_.push_back(e);
    }
    if (hook) hook(e, true);
  }
  template <typename F>
  Status Do(FsEvent e, F&& f) {
    Before(e);
    Status s = f();
    After(e, s);
    return s;
  }

  std::shared_ptr<FileSystem> posix_ = PosixFileSystem();
  std::mutex space_mu_;
  std::mutex mu_;
  std::vector<FsEvent> events_;
};

inline EmbeddedStoreConfig ConfigFor(const std::string& root, std::shared_ptr<FileSystem> fs = nullptr,
                                     std::function<int64_t()> clock = nullptr) {
  EmbeddedStoreConfig c;
  c.root = root;
  c.fs = std::move(fs);
  c.clock_ns = std::move(clock);
  return c;
}

/// Deterministic upload content.
inline std::string LogBytes(size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::string s(n, '\0');
  for (char& c : s) c = static_cast<char>(rng() & 0xff);
  return s;
}

/// SHA-256 hex, computed here independently of the store (OpenSSL one-shot EVP_Digest).
inline std::string Sha256Of(std::string_view bytes) {
  unsigned char d[EVP_MAX_MD_SIZE];
  unsigned int n = 0;
  EVP_Digest(bytes.data(), bytes.size(), d, &n, EVP_sha256(), nullptr);
  static const char kHex[] = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < n; ++i) {
    out.push_back(kHex[d[i] >> 4]);
    out.push_back(kHex[d[i] & 15]);
  }
  return out;
}

}  // namespace hdmap::storage::testing
