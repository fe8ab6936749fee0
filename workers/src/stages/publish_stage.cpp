// Stage 4: the log's change mask clustered into regions and matched with the map's tracked
// regions; evidence in regions not applied yet held aside, confirmed regions applied per the
// review policy; the new tile versions and the report committed atomically.
#include <algorithm>
#include <cmath>
#include <limits>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/tile/tile_cells.hpp"
#include "stages.hpp"

namespace hdmap::workers::stages {
namespace {

storage::ChangeType ToStoreType(core::ChangeType t) {
  switch (t) {
    case core::ChangeType::kRemoved:
      return storage::ChangeType::kRemoved;
    case core::ChangeType::kChanged:
      return storage::ChangeType::kChanged;
    default:
      return storage::ChangeType::kAdded;
  }
}

// The cells where this log disagrees with the map (ChangeCell::disagrees: added and changed
// cells whose cluster did not qualify, weaker evidence below every change threshold) that are
// in none of its detections, with the log's other cells around them: their 26 neighbours and the
// cells up to change.disagree_margin_m below (the foot of an object standing on the ground, which
// a thick ground Gaussian explains). Sorted.
std::vector<core::VoxelKey> DisagreeingCells(const core::ChangeMask& mask,
                                             const std::vector<core::ChangeRegion>& detections, double margin_m) {
  core::VoxelKeySet reported = core::MakeVoxelKeySet();
  for (const auto& d : detections) reported.insert(d.cells.begin(), d.cells.end());
  const int below = std::max(1, static_cast<int>(std::floor(margin_m / mask.resolution() + 1e-9)));
  core::VoxelKeySet out = core::MakeVoxelKeySet();
  for (const auto& c : mask.cells()) {
    if (!c.disagrees || reported.count(c.key)) continue;
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -below; dz <= 1; ++dz) {
          const core::VoxelKey k = c.key + core::VoxelKey(dx, dy, dz);
          if (reported.count(k) || !mask.Find(k)) continue;  // the seed passes both
          out.insert(k);
        }
  }
  return std::vector<core::VoxelKey>(out.begin(), out.end());  // the set's order: VoxelKeyLess
}

// What the regions a log touched do to the commit.
struct RegionEffects {
  std::map<core::TileKey, core::Tile> applied_add;  // held evidence being applied
  RemovalMap removals;                              // old surface to remove
  // Evidence cells of regions that stay held: the log's hit/miss counts there are held aside too
  // (merged, the map would show the unconfirmed surface to the next drives' change detection).
  core::VoxelKeySet held_cells = core::MakeVoxelKeySet();
};

// Moves the delta's NDT voxels holding `cells` into `*taken_tiles` (or drops them when null);
// returns the points moved.
Result<uint64_t> TakeFromDelta(const core::TileConfig& tc, const std::vector<core::VoxelKey>& cells, ChangeEvidence& ev,
                               std::map<core::TileKey, core::Tile>* taken_tiles) {
  uint64_t points = 0;
  if (cells.empty()) return points;
  const auto keys = core::NdtKeysOfCells(cells, tc.evidence_resolution, tc.ndt_resolutions);
  for (auto& [k, dt] : ev.delta) {
    std::optional<core::Tile> taken;
    HDMAP_ASSIGN_OR_RETURN(bool moved, core::TakeCells(&dt, keys, &taken));
    if (!moved) continue;
    for (const auto& c : taken->SortedCells(0)) points += c.stats.count;
    if (taken_tiles) HDMAP_RETURN_IF_ERROR(core::MergeTileInto(k, std::move(*taken), taken_tiles));
  }
  return points;
}

// Per region the log touched: its static points, and those of the disagreeing cells beside it
// (within cluster.merge_gap_m of its box: the weakly seen parts of the same object), move from
// the log's delta into the region's held evidence until the region is applied, which happens
// once it is confirmed, at once under auto-merge or when an engineer accepted it before. The
// disagreeing cells near no such region are withheld: their points are not merged (nothing that
// disagrees with the map reaches it unreviewed), nor are their evidence counts.
Result<RegionEffects> HoldOrApply(const JobContext& ctx, const std::set<uint64_t>& touched,
                                  std::vector<core::VoxelKey> disagreeing, ChangeEvidence& ev, TrackedRegions& tracked,
                                  Publication* pub) {
  const core::TileConfig& tc = ctx.in.map.tile_config;
  const double eres = tc.evidence_resolution;
  const bool auto_merge = ctx.in.map.review_policy == storage::ReviewPolicy::kAutoMerge;
  const double near = ctx.cfg.cluster.merge_gap_m;
  RegionEffects fx;
  // Takes the disagreeing cells within `near` of r's box out of `disagreeing`.
  auto beside = [&](const core::TrackedRegion& r) {
    std::vector<core::VoxelKey> out, rest;
    for (const auto& k : disagreeing) {
      const core::Vec3 c = core::VoxelCentre(k, eres);
      const bool in = (c.array() >= r.bbox_min.array() - near).all() && (c.array() <= r.bbox_max.array() + near).all();
      (in ? out : rest).push_back(k);
    }
    disagreeing = std::move(rest);
    return out;
  };
  for (uint64_t id : touched) {
    const core::TrackedRegion* r = tracked.ledger->Find(id);
    if (!r || r->status == core::RegionStatus::kDismissed) continue;
    RegionPayload& pl = tracked.payloads[id];
    const bool was_applied = pl.applied;
    pl.region = *r;
    const std::vector<core::VoxelKey> weak = beside(*r);
    if (was_applied) continue;  // the map already shows the change: this log's points merge normally
    std::vector<core::VoxelKey> cells = CellKeys(*r);
    cells.insert(cells.end(), weak.begin(), weak.end());
    HDMAP_ASSIGN_OR_RETURN(auto held, DecodeHeld(pl));
    HDMAP_ASSIGN_OR_RETURN(const uint64_t taken, TakeFromDelta(tc, cells, ev, &held));
    pub->points_held += taken;
    auto sit = tracked.stored.find(id);
    const bool accepted = sit != tracked.stored.end() && sit->second.review == storage::ReviewState::kAccepted;
    if (r->status == core::RegionStatus::kConfirmed && (auto_merge || accepted)) {
      HDMAP_RETURN_IF_ERROR(
          CollectApplication(*r, std::move(held), eres, ctx.grid, &pl, &fx.applied_add, &fx.removals));
      held.clear();
      ++pub->regions_applied;
    }
    if (!pl.applied) {
      for (const auto& c : cells) fx.held_cells.insert(c);
    }
    pl.held_tiles.clear();
    for (const auto& [k, t] : held) {
      codec::EncodeOptions eo;
      eo.profile = codec::Profile::kExact;
      eo.map_id = ctx.in.map.map_id;
      HDMAP_ASSIGN_OR_RETURN(pl.held_tiles[k], codec::EncodeTile(t, eo));
    }
  }
  HDMAP_ASSIGN_OR_RETURN(pub->points_withheld, TakeFromDelta(tc, disagreeing, ev, nullptr));
  pub->cells_withheld = disagreeing.size();
  fx.held_cells.insert(disagreeing.begin(), disagreeing.end());
  return fx;
}

// The report's row of one tracked region.
storage::ChangeRegion RegionRow(const JobContext& ctx, const core::TrackedRegion& r, uint64_t id,
                                const TrackedRegions& tracked, const core::ChangeRegion* detection) {
  const double eres = ctx.in.map.tile_config.evidence_resolution;
  storage::ChangeRegion cr;
  auto sit = tracked.stored.find(id);
  if (sit != tracked.stored.end()) cr = sit->second;
  cr.region_id = sit != tracked.stored.end() ? sit->second.region_id : "reg-" + std::to_string(id);
  cr.map_id = ctx.in.map.map_id;
  cr.type = ToStoreType(r.type);
  cr.bbox_min = r.bbox_min;
  cr.bbox_max = r.bbox_max;
  cr.volume_m3 = static_cast<double>(r.cells.size()) * eres * eres * eres;
  cr.confidence = std::clamp(r.confidence, 0.0, 1.0);
  core::Vec3 centroid = core::Vec3::Zero();
  std::set<core::TileKey> tiles;
  for (const auto& c : r.cells) {
    const core::Vec3 centre = core::VoxelCentre(c.key, eres);
    centroid += centre;
    tiles.insert(ctx.grid.KeyOf(centre));
  }
  if (!r.cells.empty()) centroid /= static_cast<double>(r.cells.size());
  auto geo = ctx.in.projector.Reverse(centroid);
  if (geo.ok()) cr.centroid_lat_deg = geo->lat_deg, cr.centroid_lon_deg = geo->lon_deg;
  cr.tiles.assign(tiles.begin(), tiles.end());
  if (detection) {
    cr.supporting_frames = std::max(cr.supporting_frames, detection->supporting_frames);
    if (std::find(cr.job_ids.begin(), cr.job_ids.end(), ctx.in.job_id) == cr.job_ids.end()) {
      cr.job_ids.push_back(ctx.in.job_id);
    }
  }
  cr.supporting_logs = static_cast<uint32_t>(r.supporting_logs.size());
  cr.state =
      r.status == core::RegionStatus::kConfirmed ? storage::RegionState::kConfirmed : storage::RegionState::kCandidate;
  cr.first_seen_ns = r.first_seen_ns;
  cr.last_seen_ns = r.last_seen_ns;
  auto pit = tracked.payloads.find(id);
  cr.held_evidence = EncodeRegionPayload(pit != tracked.payloads.end() ? pit->second : RegionPayload{});
  return cr;
}

// The x/y box of every cell the log observed, widened by how far region matching and the
// disagreeing cells beside a region reach: what the log's region tracking read of the ledger.
storage::RegionGuard GuardOf(const JobContext& ctx, const core::ChangeMask& mask, uint64_t read_at) {
  storage::RegionGuard g;
  g.read_at_map_version = read_at;
  if (mask.cells().empty()) return g;  // an empty box at the origin: still guards the named regions
  const double eres = mask.resolution();
  core::Vec3 lo = core::Vec3::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (const auto& c : mask.cells()) {
    const core::Vec3 p = core::VoxelCentre(c.key, eres);
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double reach = std::max(ctx.cfg.cluster.merge_gap_m, (ctx.cfg.ledger.match_dilation_cells + 1) * eres) + eres;
  g.min = lo - core::Vec3::Constant(reach);
  g.max = hi + core::Vec3::Constant(reach);
  return g;
}

// One attempt of Publish on `ev` (a copy: the held and withheld points are taken from it).
Result<Publication> PublishOnce(const JobContext& ctx, ChangeEvidence ev, TrackedRegions& tracked, MapSnapshot& cache,
                                const SummaryFn& summary);

}  // namespace

Result<TrackedRegions> LoadTrackedRegions(const JobContext& ctx) {
  TrackedRegions out;
  // The map version first: every region written at or before it is in the list below (a later
  // one may be too, which costs at most a spurious retry).
  HDMAP_ASSIGN_OR_RETURN(storage::MapInfo now, ctx.in.stores.tiles->GetMap(ctx.in.map.map_id));
  out.read_at_map_version = now.map_version;
  storage::ReportFilter rf;
  rf.map_id = ctx.in.map.map_id;
  rf.limit = 10000;
  HDMAP_ASSIGN_OR_RETURN(std::vector<storage::ChangeRegion> stored, ctx.in.stores.reports->ListRegions(rf));
  std::vector<core::TrackedRegion> regions;
  std::set<std::string> logs;
  uint64_t next_id = 1;
  for (auto& s : stored) {
    if (s.review == storage::ReviewState::kRejected) continue;  // discarded by an engineer
    auto p = DecodeRegionPayload(s.held_evidence);
    if (!p.ok()) return p.status().WithContext("region " + s.region_id);
    next_id = std::max(next_id, p->region.id + 1);
    for (const auto& l : p->region.supporting_logs) logs.insert(l);
    for (const auto& l : p->region.contradicting_logs) logs.insert(l);
    regions.push_back(p->region);
    out.stored[p->region.id] = std::move(s);
    out.payloads[p->region.id] = std::move(*p);
  }
  std::sort(regions.begin(), regions.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
  core::LedgerConfig lc = ctx.cfg.ledger;
  lc.confirm_logs = std::max<uint32_t>(1, ctx.in.map.confirmations_k);
  HDMAP_ASSIGN_OR_RETURN(
      core::ChangeLedger ledger,
      core::ChangeLedger::FromRegions(lc, ctx.in.map.tile_config.evidence_resolution, std::move(regions),
                                      std::vector<std::string>(logs.begin(), logs.end()), next_id));
  out.ledger.emplace(std::move(ledger));
  return out;
}

Result<Publication> Publish(const JobContext& ctx, const ChangeEvidence& evidence, TrackedRegions& tracked,
                            MapSnapshot& cache, const SummaryFn& summary) {
  return RetryConflicts<Publication>([&](int attempt) -> Result<Publication> {
    if (attempt == 0) return PublishOnce(ctx, evidence, tracked, cache, summary);
    HDMAP_ASSIGN_OR_RETURN(tracked, LoadTrackedRegions(ctx));
    HDMAP_ASSIGN_OR_RETURN(MapSnapshot fresh,
                           MapSnapshot::Open(ctx.in.stores.tiles, ctx.in.map, ctx.cfg.tile_cache_bytes));
    return PublishOnce(ctx, evidence, tracked, fresh, summary);
  });
}

namespace {

Result<Publication> PublishOnce(const JobContext& ctx, ChangeEvidence ev, TrackedRegions& tracked, MapSnapshot& cache,
                                const SummaryFn& summary) {
  const core::TileConfig& tc = ctx.in.map.tile_config;
  const std::string& map_id = ctx.in.map.map_id;
  Publication pub;
  HDMAP_ASSIGN_OR_RETURN(std::vector<core::ChangeRegion> detections, core::ClusterChanges(ev.mask, ctx.cfg.cluster));
  HDMAP_ASSIGN_OR_RETURN(core::LedgerUpdate upd, tracked.ledger->AddLog(ctx.in.log_id, detections, &ev.mask));
  pub.regions_created = upd.created.size();
  pub.regions_updated = upd.updated.size();
  pub.regions_confirmed = upd.confirmed.size();
  std::map<uint64_t, const core::ChangeRegion*> detection_of;
  for (size_t i = 0; i < upd.region_of_detection.size() && i < detections.size(); ++i) {
    detection_of[upd.region_of_detection[i]] = &detections[i];
  }
  std::set<uint64_t> touched(upd.created.begin(), upd.created.end());
  touched.insert(upd.updated.begin(), upd.updated.end());
  touched.insert(upd.confirmed.begin(), upd.confirmed.end());
  touched.insert(upd.contradicted.begin(), upd.contradicted.end());
  HDMAP_ASSIGN_OR_RETURN(
      RegionEffects fx,
      HoldOrApply(ctx, touched, DisagreeingCells(ev.mask, detections, ctx.cfg.change.disagree_margin_m), ev, tracked,
                  &pub));

  // New tile versions: map tile − removed surface + the log's static delta + applied held
  // evidence + the log's evidence counts outside held cells.
  std::map<core::TileKey, std::vector<core::KeyedEvidence>> evidence;
  for (const auto& e : ev.mask.EvidenceDelta()) {
    if (fx.held_cells.count(e.key)) continue;
    evidence[ctx.grid.KeyOf(core::VoxelCentre(e.key, tc.evidence_resolution))].push_back(e);
  }
  std::set<core::TileKey> keys;
  for (const auto& [k, t] : ev.delta) {
    if (t.NumCells(0) > 0) keys.insert(k);
  }
  for (const auto& [k, t] : fx.applied_add) keys.insert(k);
  for (const auto& [k, r] : fx.removals) keys.insert(k);
  for (const auto& [k, e] : evidence) keys.insert(k);
  storage::JobCommit commit;
  commit.map_id = map_id;
  commit.job_id = ctx.in.job_id;
  commit.region_guard = GuardOf(ctx, ev.mask, tracked.read_at_map_version);
  HDMAP_ASSIGN_OR_RETURN(commit.tiles, BuildTileWrites(cache, tc, map_id, keys, ev.delta, fx.applied_add, fx.removals,
                                                       evidence, &pub.points_merged));
  pub.tiles_updated = commit.tiles.size();

  // The report: every region this log created, updated, confirmed or contradicted.
  storage::ChangeReport& report = commit.report.emplace();
  report.map_id = map_id;
  report.job_id = ctx.in.job_id;
  report.created_ns = NowNs();
  for (uint64_t id : touched) {
    const core::TrackedRegion* r = tracked.ledger->Find(id);
    if (!r) continue;
    auto det = detection_of.find(id);
    const core::ChangeRegion* detection = det != detection_of.end() ? det->second : nullptr;
    report.regions.push_back(RegionRow(ctx, *r, id, tracked, detection));
    if (detection) {
      for (const auto& c : r->cells) pub.changed_cells.push_back(c.key);
    }
  }
  std::sort(pub.changed_cells.begin(), pub.changed_cells.end(), core::VoxelKeyLess);
  pub.changed_cells.erase(std::unique(pub.changed_cells.begin(), pub.changed_cells.end()), pub.changed_cells.end());
  pub.regions = report.regions;
  report.summary_json = summary(pub);
  HDMAP_ASSIGN_OR_RETURN(pub.map_version, ctx.in.stores.tiles->CommitJob(commit));
  pub.report_id = ReportIdOf(map_id, ctx.in.job_id);
  return pub;
}

}  // namespace

}  // namespace hdmap::workers::stages
