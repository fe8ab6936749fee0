// Stage 3: the accepted frames' points split by the dynamic filter; the static ones go to the
// change detector (against the map and the tracked regions' cells) and into the log's delta
// tiles.
#include <set>

#include "hdmap/core/tile/tile_cells.hpp"
#include "log_frames.hpp"

namespace hdmap::workers::stages {
namespace {

// The detector, loaded with every map tile within reach of an accepted frame (empty where the
// map has none) and seeded with the log's static surface and the tracked regions' cells.
Result<core::ChangeAccumulator> ChangeDetectorFor(const JobContext& ctx, const RegisteredLog& log,
                                                  const core::DynamicMap& dynamic, const core::ChangeLedger& ledger,
                                                  MapSnapshot& cache) {
  core::ChangeConfig cc = ctx.cfg.change;
  cc.num_threads = ctx.cfg.num_threads;
  cc.resolution_m = ctx.in.map.tile_config.evidence_resolution;
  HDMAP_ASSIGN_OR_RETURN(core::ChangeAccumulator acc, core::ChangeAccumulator::Create(cc));
  std::set<core::TileKey> keys;
  const double reach = cc.max_range_m + ctx.in.map.tile_config.tile_size;
  for (const auto& af : log.accepted) {
    const core::Vec3 c = af.pose.translation();
    for (const auto& k : ctx.grid.KeysInBox(c.x() - reach, c.y() - reach, c.x() + reach, c.y() + reach)) {
      keys.insert(k);
    }
  }
  for (const auto& k : keys) {
    HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> t, cache.Get(k));
    HDMAP_RETURN_IF_ERROR(acc.AddMapTile(t ? *t : core::Tile(k, ctx.in.map.tile_config)));
  }
  HDMAP_RETURN_IF_ERROR(acc.SeedCells(dynamic.StaticVoxelCentres()));
  const core::Points tracked = ledger.TrackedCellCentres();
  if (!tracked.empty()) HDMAP_RETURN_IF_ERROR(acc.SeedCells(tracked));
  return acc;
}

}  // namespace

Result<ChangeEvidence> DetectChanges(const JobContext& ctx, const RegisteredLog& log, const core::DynamicMap& dynamic,
                                     const core::ChangeLedger& ledger, MapSnapshot& cache, FrameObserver* observer) {
  const auto t0 = std::chrono::steady_clock::now();
  HDMAP_ASSIGN_OR_RETURN(core::ChangeAccumulator detector, ChangeDetectorFor(ctx, log, dynamic, ledger, cache));
  ChangeEvidence out;
  const bool remove_dynamic = ctx.cfg.remove_dynamic;
  // Each accepted frame's weight in looks, from the registered trajectory (the sensor's lever arm
  // is fixed, so the vehicle's travel is the sensor's).
  std::vector<core::Vec3> positions;
  positions.reserve(log.accepted.size());
  for (const auto& af : log.accepted) positions.push_back(af.pose.translation());
  const std::vector<double> looks = core::FrameLooks(positions, ctx.cfg.change);
  // Prepared in parallel: the work points in the map frame split by the dynamic filter, the kept
  // ones in tiles.
  struct ChangeFrame {
    core::Points kept, removed;
    core::Vec3 origin;
    std::map<core::TileKey, core::Tile> delta;  // merged into out.delta in log order
  };
  auto prepare = [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const AcceptedFrame* af,
                     const core::VehicleMotion& motion) -> Result<ChangeFrame> {
    ChangeFrame c;
    const bool observe = observer && remove_dynamic;
    std::vector<uint8_t> labels;
    core::Points full;
    HDMAP_ASSIGN_OR_RETURN(core::Points pts, observe ? WorkPoints(ctx.cfg, f, rig, motion, &labels, &full)
                                                     : WorkPoints(ctx.cfg, f, rig, motion));
    if (observe) HDMAP_RETURN_IF_ERROR(observer->OnFrame({f, af->pose, full, labels, dynamic}));
    core::Points map_pts = core::Transformed(af->pose, pts);
    c.kept = remove_dynamic ? dynamic.RemoveDynamic(map_pts, &c.removed) : std::move(map_pts);
    c.origin = SensorOrigin(f, rig, af->pose);
    core::InsertIntoTiles(c.kept, ctx.in.job_id, ctx.in.map.tile_config, &c.delta);
    return c;
  };
  auto consume = [&](const hdmap::v1::DriveLogFrame&, const storage::SensorRig&, const AcceptedFrame* af,
                     ChangeFrame&& c) -> Status {
    out.points_dynamic += c.removed.size();
    // The points dynamic removal took out still mark their cells as occupied (not as evidence).
    const double frame_looks = looks[static_cast<size_t>(af - log.accepted.data())];
    HDMAP_RETURN_IF_ERROR(
        detector.AddFrame(c.kept, c.origin, af->stamp_ns, af->quality, &c.removed, frame_looks).status());
    for (auto& [k, t] : c.delta) HDMAP_RETURN_IF_ERROR(core::MergeTileInto(k, std::move(t), &out.delta));
    return Status::Ok();
  };
  HDMAP_RETURN_IF_ERROR(StreamFrames<ChangeFrame>(ctx, "change", &log, log.frames.size(), prepare, consume).status());
  out.mask = detector.Finish();
  out.ms = MsSince(t0);
  return out;
}

}  // namespace hdmap::workers::stages
