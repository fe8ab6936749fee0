// SqliteTileStore: maps, immutable tile versions over content-addressed blobs, atomic job commits.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <set>

#include "engine.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "regions.hpp"
#include "store_factories.hpp"

namespace hdmap::storage {
namespace {

constexpr size_t kMaxProjectorYaml = 1u << 20;
constexpr uint32_t kMaxConfirmationsK = 1000;

std::string FormatResolutions(const std::vector<double>& r) {
  std::string out;
  for (double v : r) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.17g", v);
    if (!out.empty()) out.push_back(',');
    out += buf;
  }
  return out;
}

Result<std::vector<double>> ParseResolutions(const std::string& text) {
  std::vector<double> out;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t end = text.find(',', pos);
    if (end == std::string::npos) end = text.size();
    const std::string item = text.substr(pos, end - pos);
    char* e = nullptr;
    const double v = std::strtod(item.c_str(), &e);
    if (item.empty() || *e != '\0') return Status::DataLoss("maps.ndt_resolutions: malformed '" + text + "'");
    out.push_back(v);
    pos = end + 1;
  }
  return out;
}

constexpr const char* kMapSelect =
    "SELECT map_id, projector_yaml, tile_size, ndt_resolutions, evidence_resolution, review_policy, "
    "confirmations_k, created_ns, map_version FROM maps";

Result<MapInfo> ReadMapRow(const sql::Stmt& s) {
  MapInfo m;
  m.map_id = s.Text(0);
  m.projector_yaml = s.Text(1);
  m.tile_config.tile_size = s.Double(2);
  HDMAP_ASSIGN_OR_RETURN(m.tile_config.ndt_resolutions, ParseResolutions(s.Text(3)));
  m.tile_config.evidence_resolution = s.Double(4);
  m.review_policy = static_cast<ReviewPolicy>(s.Int(5));
  m.confirmations_k = static_cast<uint32_t>(s.UInt(6));
  m.created_ns = s.Int(7);
  m.map_version = s.UInt(8);
  return m;
}

Result<MapInfo> LoadMap(sql::Connection& c, const std::string& map_id) {
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kMapSelect) + " WHERE map_id = ?1"));
  HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map_id).Step());
  if (!row) return Status::NotFound("map '" + map_id + "' not found");
  return ReadMapRow(s);
}

Result<uint64_t> AppliedAt(sql::Connection& c, const std::string& map_id, const std::string& job_id) {
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                         c.Prepare("SELECT map_version FROM applied_jobs WHERE map_id = ?1 AND job_id = ?2"));
  HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map_id).Bind(2, job_id).Step());
  return row ? s.UInt(0) : 0;
}

// Columns of a tile version with its blobs' hashes and sizes.
constexpr const char* kTileSelect =
    "SELECT t.ix, t.iy, t.version, t.map_version, t.job_id, t.deleted, t.created_ns, "
    "t.exact_sha256, e.content_hash, e.bytes, t.compact_sha256, c.content_hash, c.bytes "
    "FROM tile_versions t LEFT JOIN blobs e ON e.sha256 = t.exact_sha256 "
    "LEFT JOIN blobs c ON c.sha256 = t.compact_sha256 ";

struct TileRow {
  TileVersionInfo info;
  std::string exact_sha, compact_sha;
};

TileRow ReadTileRow(const sql::Stmt& s, const std::string& map_id) {
  TileRow r;
  r.info.map_id = map_id;
  r.info.key = {static_cast<int32_t>(s.Int(0)), static_cast<int32_t>(s.Int(1))};
  r.info.version = s.UInt(2);
  r.info.map_version = s.UInt(3);
  r.info.job_id = s.Text(4);
  r.info.deleted = s.Int(5) != 0;
  r.info.created_ns = s.Int(6);
  r.exact_sha = s.Text(7);
  r.info.exact_hash = s.Text(8);
  r.info.exact_bytes = s.UInt(9);
  r.compact_sha = s.Text(10);
  r.info.compact_hash = s.Text(11);
  r.info.compact_bytes = s.UInt(12);
  return r;
}

// Every row of a kTileSelect statement.
Status ReadTileRows(sql::Stmt& s, const std::string& map_id, std::vector<TileVersionInfo>* out) {
  while (true) {
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) return Status::Ok();
    out->push_back(ReadTileRow(s, map_id).info);
  }
}

std::string KeyName(core::TileKey k) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "(%d, %d)", static_cast<int>(k.ix), static_cast<int>(k.iy));
  return buf;
}

// The tile index range covering coordinates [lo, hi] (clamped to int32).
std::pair<int64_t, int64_t> KeyRange(double lo, double hi, double tile_size) {
  auto clamp = [](double v) {
    return static_cast<int64_t>(std::clamp(std::floor(v), static_cast<double>(std::numeric_limits<int32_t>::min()),
                                           static_cast<double>(std::numeric_limits<int32_t>::max())));
  };
  return {clamp(lo / tile_size), clamp(hi / tile_size)};
}

Status ValidateBox(const std::optional<std::pair<core::Vec3, core::Vec3>>& bbox, const char* field) {
  if (!bbox) return Status::Ok();
  const core::Vec3& a = bbox->first;
  const core::Vec3& b = bbox->second;
  if (!std::isfinite(a.x()) || !std::isfinite(a.y()) || !std::isfinite(b.x()) || !std::isfinite(b.y())) {
    return Status::InvalidArgument(std::string(field) + ": coordinates must be finite");
  }
  if (a.x() > b.x() || a.y() > b.y()) return Status::InvalidArgument(std::string(field) + ": min > max");
  return Status::Ok();
}

// A blob of a TileWrite must decode and describe exactly this tile of this map.
Status CheckBlob(const std::string& blob, codec::Profile profile, const core::TileKey& key, const MapInfo& map,
                 const std::string& field, uint64_t max_bytes) {
  if (blob.empty()) return Status::InvalidArgument(field + ": empty (only a deletion has no blobs)");
  if (blob.size() > max_bytes) {
    return Status::InvalidArgument(field + ": " + std::to_string(blob.size()) + " bytes exceed the limit of " +
                                   std::to_string(max_bytes));
  }
  codec::DecodeOptions o;
  o.max_bytes = max_bytes;
  auto d = codec::DecodeTile(blob, o);
  if (!d.ok()) return Status::InvalidArgument(field + ": does not decode: " + d.status().ToString());
  const codec::TileHeader& h = d->header;
  if (h.profile != profile) {
    return Status::InvalidArgument(field + ": profile " + codec::ProfileName(h.profile) + ", expected " +
                                   codec::ProfileName(profile));
  }
  if (h.map_id != map.map_id) {
    return Status::InvalidArgument(field + ": encoded for map '" + h.map_id + "', not '" + map.map_id + "'");
  }
  if (h.key != key)
    return Status::InvalidArgument(field + ": encodes tile " + KeyName(h.key) + ", not " + KeyName(key));
  const core::TileConfig& tc = map.tile_config;
  if (h.tile_size != tc.tile_size) {
    return Status::InvalidArgument(field + ": tile size " + std::to_string(h.tile_size) + " m, the map's is " +
                                   std::to_string(tc.tile_size) + " m");
  }
  if (h.layers.size() != tc.ndt_resolutions.size()) {
    return Status::InvalidArgument(field + ": " + std::to_string(h.layers.size()) + " NDT layers, the map has " +
                                   std::to_string(tc.ndt_resolutions.size()));
  }
  for (size_t i = 0; i < h.layers.size(); ++i) {
    if (h.layers[i].resolution_m != tc.ndt_resolutions[i]) {
      return Status::InvalidArgument(field + ": layer " + std::to_string(i) + " resolution " +
                                     std::to_string(h.layers[i].resolution_m) + " m, the map's is " +
                                     std::to_string(tc.ndt_resolutions[i]) + " m");
    }
  }
  if (profile == codec::Profile::kExact && h.evidence.resolution_m != tc.evidence_resolution) {
    return Status::InvalidArgument(field + ": evidence resolution " + std::to_string(h.evidence.resolution_m) +
                                   " m, the map's is " + std::to_string(tc.evidence_resolution) + " m");
  }
  return Status::Ok();
}

class SqliteTileStore final : public TileStore {
 public:
  explicit SqliteTileStore(std::shared_ptr<Engine> e) : e_(std::move(e)) {}

  Status CreateMap(const MapInfo& map) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map.map_id));
    HDMAP_RETURN_IF_ERROR(map.tile_config.Validate().WithContext("tile_config"));
    if (map.tile_config.ndt_resolutions.empty()) {
      return Status::InvalidArgument("tile_config.ndt_resolutions: at least one layer");
    }
    HDMAP_RETURN_IF_ERROR(ValidateSettings(map.review_policy, map.confirmations_k));
    if (map.projector_yaml.size() > kMaxProjectorYaml) {
      return Status::InvalidArgument("projector_yaml: larger than 1 MiB");
    }
    const int64_t now = e_->Now();
    return e_->db().Write([&](sql::Connection& c) -> Status {
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM maps WHERE map_id = ?1"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map.map_id).Step());
        if (row) return Status::AlreadyExists("map '" + map.map_id + "' already exists");
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("INSERT INTO maps(map_id, projector_yaml, tile_size, ndt_resolutions, "
                                       "evidence_resolution, review_policy, confirmations_k, created_ns, map_version) "
                                       "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, 0)"));
      return s.Bind(1, map.map_id)
          .Bind(2, map.projector_yaml)
          .Bind(3, map.tile_config.tile_size)
          .Bind(4, FormatResolutions(map.tile_config.ndt_resolutions))
          .Bind(5, map.tile_config.evidence_resolution)
          .Bind(6, static_cast<int>(map.review_policy))
          .Bind(7, map.confirmations_k)
          .Bind(8, map.created_ns != 0 ? map.created_ns : now)
          .Run();
    });
  }

  Result<MapInfo> GetMap(const std::string& map_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    MapInfo out;
    HDMAP_RETURN_IF_ERROR(e_->db().ReadEach([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(out, LoadMap(c, map_id));
      return Status::Ok();
    }));
    return out;
  }

  Result<std::vector<MapInfo>> ListMaps() override {
    std::vector<MapInfo> out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kMapSelect) + " ORDER BY map_id"));
      while (true) {
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) break;
        HDMAP_ASSIGN_OR_RETURN(MapInfo m, ReadMapRow(s));
        out.push_back(std::move(m));
      }
      return Status::Ok();
    }));
    return out;
  }

  Status UpdateMapSettings(const std::string& map_id, ReviewPolicy policy, uint32_t confirmations_k) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    HDMAP_RETURN_IF_ERROR(ValidateSettings(policy, confirmations_k));
    return e_->db().Write([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("UPDATE maps SET review_policy = ?2, confirmations_k = ?3 WHERE map_id = ?1"));
      HDMAP_RETURN_IF_ERROR(s.Bind(1, map_id).Bind(2, static_cast<int>(policy)).Bind(3, confirmations_k).Run());
      if (c.Changes() == 0) return Status::NotFound("map '" + map_id + "' not found");
      return Status::Ok();
    });
  }

  Result<uint64_t> CommitJob(const JobCommit& commit) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(commit.map_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", commit.job_id));
    if (commit.report) HDMAP_RETURN_IF_ERROR(ValidateReport(*commit.report, commit.map_id, commit.job_id));
    if (commit.region_guard) {
      const RegionGuard& g = *commit.region_guard;
      HDMAP_RETURN_IF_ERROR(ValidateBox(std::make_pair(g.min, g.max), "region_guard"));
    }
    {
      std::set<core::TileKey> keys;
      for (const TileWrite& w : commit.tiles) {
        if (!keys.insert(w.key).second) {
          return Status::InvalidArgument("tiles: tile " + KeyName(w.key) + " appears twice in one commit");
        }
      }
    }
    // Cheap checks first, so a retried job costs no blob writes.
    MapInfo map;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(map, LoadMap(c, commit.map_id));
      HDMAP_ASSIGN_OR_RETURN(uint64_t at, AppliedAt(c, commit.map_id, commit.job_id));
      if (at != 0) return AlreadyApplied(commit, at);
      return Status::Ok();
    }));
    // Every blob must decode and describe this tile of this map (all checked, in parallel, so the
    // error reported is the first tile's whatever the thread timing).
    const uint64_t max_blob = e_->config().max_blob_bytes;
    const int threads = e_->config().commit_threads;
    HDMAP_RETURN_IF_ERROR(ParallelFor(commit.tiles.size(), threads, false, [&](size_t i) -> Status {
      const TileWrite& w = commit.tiles[i];
      const std::string f = "tiles[" + std::to_string(i) + "]";
      if (w.deleted) {
        if (!w.exact_blob.empty() || !w.compact_blob.empty()) {
          return Status::InvalidArgument(f + ": a deletion carries no blobs");
        }
        return Status::Ok();
      }
      HDMAP_RETURN_IF_ERROR(CheckBlob(w.exact_blob, codec::Profile::kExact, w.key, map, f + ".exact_blob", max_blob));
      return CheckBlob(w.compact_blob, codec::Profile::kCompact, w.key, map, f + ".compact_blob", max_blob);
    }));
    // Blobs first (write + fsync + rename, then the directory fsyncs): durable before the
    // metadata that names them commits, so no reader can ever see a version without its bytes.
    std::vector<BlobRef> written(2 * commit.tiles.size());
    HDMAP_RETURN_IF_ERROR(ParallelFor(commit.tiles.size(), threads, true, [&](size_t i) -> Status {
      const TileWrite& w = commit.tiles[i];
      if (w.deleted) return Status::Ok();
      HDMAP_ASSIGN_OR_RETURN(written[2 * i], e_->WriteBlob(w.exact_blob, codec::ContentHash(w.exact_blob)));
      HDMAP_ASSIGN_OR_RETURN(written[2 * i + 1], e_->WriteBlob(w.compact_blob, codec::ContentHash(w.compact_blob)));
      return Status::Ok();
    }));
    std::vector<BlobRef> refs;
    std::vector<std::pair<int, int>> ref_of(commit.tiles.size(), {-1, -1});
    for (size_t i = 0; i < commit.tiles.size(); ++i) {
      if (commit.tiles[i].deleted) continue;
      ref_of[i] = {static_cast<int>(refs.size()), static_cast<int>(refs.size() + 1)};
      refs.push_back(std::move(written[2 * i]));
      refs.push_back(std::move(written[2 * i + 1]));
    }
    HDMAP_RETURN_IF_ERROR(e_->SyncBlobDirs(refs));

    const int64_t now = e_->Now();
    uint64_t new_version = 0;
    HDMAP_RETURN_IF_ERROR(e_->WriteAnnounced([&](sql::Connection& c) -> Status {
      // Blobs named below must not be swept meanwhile (SweepOrphanBlobs).
      HDMAP_RETURN_IF_ERROR(Engine::LockBlobs(c, false));
      // Lock the map row first: commits to one map queue here (PostgreSQL: the later one is
      // aborted for the conflict and re-run on the new state) instead of colliding later on the
      // map version's unique index, which would be a constraint error, not a retry.
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("UPDATE maps SET map_version = map_version WHERE map_id = ?1"));
        HDMAP_RETURN_IF_ERROR(s.Bind(1, commit.map_id).Run());
      }
      HDMAP_ASSIGN_OR_RETURN(MapInfo current, LoadMap(c, commit.map_id));
      HDMAP_ASSIGN_OR_RETURN(uint64_t at, AppliedAt(c, commit.map_id, commit.job_id));
      if (at != 0) return AlreadyApplied(commit, at);
      new_version = current.map_version + 1;
      if (commit.region_guard) HDMAP_RETURN_IF_ERROR(CheckRegionGuard(c, commit.map_id, *commit.region_guard));
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("INSERT INTO applied_jobs(map_id, job_id, map_version, tiles, "
                                                      "applied_ns) VALUES (?1, ?2, ?3, ?4, ?5)"));
        HDMAP_RETURN_IF_ERROR(s.Bind(1, commit.map_id)
                                  .Bind(2, commit.job_id)
                                  .Bind(3, new_version)
                                  .Bind(4, static_cast<int64_t>(commit.tiles.size()))
                                  .Bind(5, now)
                                  .Run());
      }
      for (const BlobRef& r : refs) {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("INSERT INTO blobs(sha256, bytes, content_hash, created_ns) "
                                                      "VALUES (?1, ?2, ?3, ?4) ON CONFLICT DO NOTHING"));
        HDMAP_RETURN_IF_ERROR(s.Bind(1, r.sha256).Bind(2, r.bytes).Bind(3, r.content_hash).Bind(4, now).Run());
      }
      for (size_t i = 0; i < commit.tiles.size(); ++i) {
        const TileWrite& w = commit.tiles[i];
        uint64_t prev = 0;
        bool prev_deleted = true;
        {
          HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT version, deleted FROM tile_versions WHERE map_id = ?1 "
                                                        "AND ix = ?2 AND iy = ?3 ORDER BY version DESC LIMIT 1"));
          HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, commit.map_id).Bind(2, w.key.ix).Bind(3, w.key.iy).Step());
          if (row) {
            prev = s.UInt(0);
            prev_deleted = s.Int(1) != 0;
          }
        }
        if (w.base_version && *w.base_version != (prev_deleted ? 0 : prev)) {
          return Status(StatusCode::kAborted, "tiles[" + std::to_string(i) + "]: tile " + KeyName(w.key) + " of map '" +
                                                  commit.map_id + "' was computed from version " +
                                                  std::to_string(*w.base_version) +
                                                  " but another job committed it since (latest " +
                                                  (prev_deleted ? "0" : std::to_string(prev)) +
                                                  "): recompute from a fresh snapshot and retry");
        }
        if (w.deleted && prev_deleted) {
          return Status::FailedPrecondition("tiles[" + std::to_string(i) + "]: tile " + KeyName(w.key) +
                                            " has no live version to delete");
        }
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                               c.Prepare("INSERT INTO tile_versions(map_id, ix, iy, version, map_version, job_id, "
                                         "deleted, exact_sha256, compact_sha256, created_ns) "
                                         "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)"));
        s.Bind(1, commit.map_id).Bind(2, w.key.ix).Bind(3, w.key.iy).Bind(4, prev + 1).Bind(5, new_version);
        s.Bind(6, commit.job_id).Bind(7, w.deleted).Bind(10, now);
        if (w.deleted) {
          s.BindNull(8).BindNull(9);
        } else {
          s.Bind(8, refs[ref_of[i].first].sha256).Bind(9, refs[ref_of[i].second].sha256);
        }
        HDMAP_RETURN_IF_ERROR(s.Run());
      }
      if (commit.report) {
        HDMAP_RETURN_IF_ERROR(WriteReport(c, *commit.report, commit.map_id, commit.job_id, new_version, now,
                                          commit.region_guard ? &*commit.region_guard : nullptr));
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("UPDATE maps SET map_version = ?2 WHERE map_id = ?1"));
      return s.Bind(1, commit.map_id).Bind(2, new_version).Run();
    }));
    return new_version;
  }

  Result<BlobSweep> SweepOrphanBlobs(int64_t grace_ns, bool dry_run) override {
    if (grace_ns < 0) return Status::InvalidArgument("grace_ns: must be >= 0");
    BlobSweep out;
    HDMAP_ASSIGN_OR_RETURN(std::vector<Engine::StoredBlob> listed, e_->ListBlobs());
    out.examined = listed.size();
    const int64_t cutoff = e_->Now() - grace_ns;
    std::vector<Engine::StoredBlob> old;
    for (auto& b : listed) {
      if (b.written_ns < cutoff) old.push_back(std::move(b));
    }
    // In batches, each under the exclusive blob lock; READ COMMITTED on PostgreSQL, so the row
    // check sees every commit that held the lock before (a snapshot taken before the lock
    // wait would miss them).
    constexpr size_t kBatch = 256;
    for (size_t first = 0; first < old.size(); first += kBatch) {
      const size_t last = std::min(old.size(), first + kBatch);
      uint64_t orphans = 0, deleted = 0, bytes = 0;
      HDMAP_RETURN_IF_ERROR(e_->db().WriteRowLocked([&](sql::Connection& c) -> Status {
        orphans = deleted = bytes = 0;  // a re-run starts over
        HDMAP_RETURN_IF_ERROR(Engine::LockBlobs(c, true));
        std::vector<size_t> unnamed;
        for (size_t i = first; i < last; ++i) {
          HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM blobs WHERE sha256 = ?1"));
          HDMAP_ASSIGN_OR_RETURN(bool named, s.Bind(1, old[i].sha256).Step());
          if (!named) unnamed.push_back(i);
        }
        // Their times now, under the lock: a commit that wrote or reused one since the listing
        // has refreshed it.
        std::vector<std::string> shas;
        for (size_t i : unnamed) shas.push_back(old[i].sha256);
        HDMAP_ASSIGN_OR_RETURN(auto written, e_->BlobWrittenNs(shas));
        for (size_t i : unnamed) {
          auto w = written.find(old[i].sha256);
          if (w == written.end() || w->second >= cutoff) continue;
          ++orphans;
          if (dry_run) continue;
          HDMAP_RETURN_IF_ERROR(e_->DeleteBlob(old[i].sha256));
          ++deleted;
          bytes += old[i].bytes;
        }
        return Status::Ok();
      }));
      out.orphans += orphans;
      out.deleted += deleted;
      out.bytes_deleted += bytes;
    }
    return out;
  }

  Result<bool> IsJobApplied(const std::string& map_id, const std::string& job_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    bool applied = false;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_RETURN_IF_ERROR(LoadMap(c, map_id).status());
      HDMAP_ASSIGN_OR_RETURN(uint64_t at, AppliedAt(c, map_id, job_id));
      applied = at != 0;
      return Status::Ok();
    }));
    return applied;
  }

  Result<std::vector<TileVersionInfo>> ListTiles(const TileQuery& query) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(query.map_id));
    HDMAP_RETURN_IF_ERROR(ValidateBox(query.bbox, "bbox"));
    std::vector<TileVersionInfo> out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(MapInfo map, LoadMap(c, query.map_id));
      const uint64_t at = query.at_map_version.value_or(map.map_version);
      if (at > map.map_version) {
        return Status::OutOfRange("at_map_version: " + std::to_string(at) + " is beyond map '" + map.map_id +
                                  "' version " + std::to_string(map.map_version));
      }
      std::pair<int64_t, int64_t> xr{std::numeric_limits<int32_t>::min(), std::numeric_limits<int32_t>::max()};
      std::pair<int64_t, int64_t> yr = xr;
      if (query.bbox) {
        xr = KeyRange(query.bbox->first.x(), query.bbox->second.x(), map.tile_config.tile_size);
        yr = KeyRange(query.bbox->first.y(), query.bbox->second.y(), map.tile_config.tile_size);
      }
      HDMAP_ASSIGN_OR_RETURN(
          sql::Stmt s,
          c.Prepare(std::string(kTileSelect) +
                    "WHERE t.map_id = ?1 AND t.map_version <= ?2 AND t.ix BETWEEN ?3 AND ?4 "
                    "AND t.iy BETWEEN ?5 AND ?6 AND (?7 OR t.deleted = 0) AND t.version = "
                    "(SELECT MAX(v.version) FROM tile_versions v WHERE v.map_id = t.map_id AND v.ix = t.ix "
                    "AND v.iy = t.iy AND v.map_version <= ?2) "
                    "AND (t.ix > ?8 OR ?8 IS NULL OR (t.ix = ?8 AND t.iy > ?9)) ORDER BY t.ix, t.iy LIMIT ?10"));
      s.Bind(1, query.map_id).Bind(2, at).Bind(3, xr.first).Bind(4, xr.second).Bind(5, yr.first).Bind(6, yr.second);
      s.Bind(7, query.include_deleted);
      if (query.after_key) s.Bind(8, int64_t{query.after_key->ix}).Bind(9, int64_t{query.after_key->iy});
      s.Bind(10, query.limit == 0 ? std::numeric_limits<int64_t>::max() : int64_t{query.limit});
      while (true) {
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) break;
        out.push_back(ReadTileRow(s, query.map_id).info);
      }
      return Status::Ok();
    }));
    return out;
  }

  Result<TileVersionInfo> GetTileInfo(const std::string& map_id, core::TileKey key, uint64_t version) override {
    HDMAP_ASSIGN_OR_RETURN(TileRow r, FindTile(map_id, key, version));
    return r.info;
  }

  Result<std::string> ReadTileBlob(const std::string& map_id, core::TileKey key, uint64_t version,
                                   int profile) override {
    if (profile != static_cast<int>(codec::Profile::kExact) && profile != static_cast<int>(codec::Profile::kCompact)) {
      return Status::InvalidArgument("profile: " + std::to_string(profile) + " (1 = exact, 2 = compact)");
    }
    HDMAP_ASSIGN_OR_RETURN(TileRow r, FindTile(map_id, key, version));
    if (r.info.deleted) {
      return Status::NotFound("tile " + KeyName(key) + " of map '" + map_id + "' is deleted at version " +
                              std::to_string(r.info.version));
    }
    const bool exact = profile == static_cast<int>(codec::Profile::kExact);
    return e_->ReadBlob(exact ? r.exact_sha : r.compact_sha, exact ? r.info.exact_bytes : r.info.compact_bytes,
                        exact ? r.info.exact_hash : r.info.compact_hash);
  }

  Result<std::vector<TileVersionInfo>> JobTiles(const std::string& map_id, const std::string& job_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    std::vector<TileVersionInfo> out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_RETURN_IF_ERROR(LoadMap(c, map_id).status());
      HDMAP_ASSIGN_OR_RETURN(uint64_t at, AppliedAt(c, map_id, job_id));
      if (at == 0) return Status::NotFound("job '" + job_id + "' was never applied to map '" + map_id + "'");
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kTileSelect) +
                                                    "WHERE t.map_id = ?1 AND t.map_version = ?2 ORDER BY t.ix, t.iy"));
      s.Bind(1, map_id).Bind(2, at);
      return ReadTileRows(s, map_id, &out);
    }));
    return out;
  }

  Result<std::vector<TileVersionInfo>> ChangedSince(const std::string& map_id, uint64_t map_version) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    std::vector<TileVersionInfo> out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(MapInfo map, LoadMap(c, map_id));
      if (map_version > map.map_version) {
        return Status::OutOfRange("map_version: " + std::to_string(map_version) + " is beyond map '" + map_id +
                                  "' version " + std::to_string(map.map_version));
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kTileSelect) +
                                                    "WHERE t.map_id = ?1 AND t.map_version > ?2 AND t.version = "
                                                    "(SELECT MAX(v.version) FROM tile_versions v WHERE v.map_id = "
                                                    "t.map_id AND v.ix = t.ix AND v.iy = t.iy) ORDER BY t.ix, t.iy"));
      s.Bind(1, map_id).Bind(2, map_version);
      return ReadTileRows(s, map_id, &out);
    }));
    return out;
  }

 private:
  static Status ValidateSettings(ReviewPolicy policy, uint32_t k) {
    const int p = static_cast<int>(policy);
    if (p < 0 || p > 1) return Status::InvalidArgument("review_policy: unknown value " + std::to_string(p));
    if (k < 1 || k > kMaxConfirmationsK) {
      return Status::InvalidArgument("confirmations_k: must be in [1, " + std::to_string(kMaxConfirmationsK) + "]");
    }
    return Status::Ok();
  }

  static Status AlreadyApplied(const JobCommit& commit, uint64_t at) {
    return Status::AlreadyExists("job '" + commit.job_id + "' is already applied to map '" + commit.map_id +
                                 "' (map version " + std::to_string(at) + ")");
  }

  Result<TileRow> FindTile(const std::string& map_id, core::TileKey key, uint64_t version) {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    TileRow out;
    // One row; the map is read only to word a miss (a tile lookup is the hot path of GetTile).
    HDMAP_RETURN_IF_ERROR(e_->db().ReadEach([&](sql::Connection& c) -> Status {
      const std::string where = version == 0 ? "WHERE t.map_id = ?1 AND t.ix = ?2 AND t.iy = ?3 "
                                               "ORDER BY t.version DESC LIMIT 1"
                                             : "WHERE t.map_id = ?1 AND t.ix = ?2 AND t.iy = ?3 AND t.version = ?4";
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(kTileSelect + where));
      s.Bind(1, map_id).Bind(2, key.ix).Bind(3, key.iy);
      if (version != 0) s.Bind(4, version);
      HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
      if (row) {
        out = ReadTileRow(s, map_id);
        return Status::Ok();
      }
      HDMAP_RETURN_IF_ERROR(LoadMap(c, map_id).status());
      return Status::NotFound(
          "tile " + KeyName(key) + " of map '" + map_id + "'" +
          (version == 0 ? std::string(" has no version") : " has no version " + std::to_string(version)));
    }));
    return out;
  }

  std::shared_ptr<Engine> e_;
};

}  // namespace

std::shared_ptr<TileStore> NewSqliteTileStore(std::shared_ptr<Engine> engine) {
  return std::make_shared<SqliteTileStore>(std::move(engine));
}

}  // namespace hdmap::storage
