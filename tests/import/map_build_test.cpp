// Map building from drive logs (tools/import map_builder.hpp): the tiles equal direct insertion of
// the transformed points, spilling changes nothing, GNSS/INS poses give the same map as logged poses,
// deskewing, NDT refinement of perturbed poses, the evidence layer (hits on a wall, misses in front
// of it and through a removed object, deterministic), and bad input.
#include <gtest/gtest.h>

#include <filesystem>

#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"
#include "kitti_fixture.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using core::Pose;
using core::Vec3;
using testing::kDeg;

struct SimFrame {
  Pose T_local_vehicle;  // truth
  core::Points scan;     // sensor frame
  std::vector<float> offsets;
};

struct LogSpec {
  bool with_pose = true;
  bool with_gnss = false;
  std::vector<Pose> logged;  // poses written (default: truth)
  Pose T_vehicle_sensor = core::PoseFromXyzRpy(0.8, 0.1, 1.7, 0.01, -0.02, 0.03);
  Pose T_vehicle_gnss = core::PoseFromXyzRpy(-0.4, 0.2, 1.9, 0, 0, 0);
  std::vector<int> no_fix;  // frames whose GNSS has fix type NONE
  double gnss_noise_m = 0.0;  // uniform ± this on each axis of the fix (white)
  bool odometry = false;      // wheel odometry: the true motion since the previous frame
};

// Writes a log of `frames` (scans in the sensor frame), frame k at kFixtureT0 + k · 0.1 s.
void WriteLog(const std::string& path, const std::vector<SimFrame>& frames, const LogSpec& spec) {
  hdmap::v1::DriveLogHeader h;
  h.set_format_version(1);
  h.set_log_id("drive-7");
  h.set_map_id("street-map");
  h.set_start_time_ns(testing::kFixtureT0);
  auto* s = h.add_sensors();
  s->set_id("lidar");
  testing::SetPose(spec.T_vehicle_sensor, s->mutable_t_vehicle_sensor());
  testing::SetPose(spec.T_vehicle_gnss, h.mutable_t_vehicle_gnss());
  if (spec.with_pose) h.set_local_frame("street_world");
  storage::LogWriterConfig wc;
  wc.sync = false;
  wc.overwrite = true;
  auto w = storage::LogWriter::Open(path, wc);
  ASSERT_TRUE(w.ok());
  ASSERT_TRUE((*w)->WriteHeader(h).ok());
  auto proj = core::MapProjector::Create(testing::FixtureWorld());
  ASSERT_TRUE(proj.ok());
  for (size_t k = 0; k < frames.size(); ++k) {
    hdmap::v1::DriveLogFrame f;
    f.set_sensor_id("lidar");
    f.set_index(k);
    f.set_timestamp_ns(testing::kFixtureT0 + static_cast<int64_t>(k) * 100000000LL);
    const Pose& T = spec.logged.empty() ? frames[k].T_local_vehicle : spec.logged[k];
    if (spec.with_pose) testing::SetPose(T, f.mutable_t_local_vehicle());
    if (spec.odometry) {
      const Pose& a = frames[k == 0 ? 0 : k - 1].T_local_vehicle;
      const Pose& b = frames[k == 0 ? 1 : k].T_local_vehicle;
      const Pose d = a.inverse() * b;
      f.mutable_odometry()->set_speed_mps(d.translation().head<2>().norm() / 0.1);
      f.mutable_odometry()->set_yaw_rate_rps(std::atan2(d.linear()(1, 0), d.linear()(0, 0)) / 0.1);
    }
    if (spec.with_gnss) {
      std::mt19937 noise_rng(static_cast<unsigned>(k) * 7919u + 3u);
      std::uniform_real_distribution<double> un(-spec.gnss_noise_m, spec.gnss_noise_m);
      const Vec3 antenna = T * spec.T_vehicle_gnss.translation() + Vec3(un(noise_rng), un(noise_rng), un(noise_rng));
      auto g = proj->Reverse(antenna);
      auto R_map_enu = proj->RotationMapFromEnu(g->lat_deg, g->lon_deg);
      const Eigen::Quaterniond q(R_map_enu->transpose() * T.linear());
      f.mutable_gnss()->set_latitude_deg(g->lat_deg);
      f.mutable_gnss()->set_longitude_deg(g->lon_deg);
      f.mutable_gnss()->set_height_m(g->height_m);
      const bool none = std::find(spec.no_fix.begin(), spec.no_fix.end(), static_cast<int>(k)) != spec.no_fix.end();
      f.mutable_gnss()->set_fix_type(none ? hdmap::v1::GNSS_FIX_NONE : hdmap::v1::GNSS_FIX_RTK_FIXED);
      f.mutable_ins()->set_qw(q.w());
      f.mutable_ins()->set_qx(q.x());
      f.mutable_ins()->set_qy(q.y());
      f.mutable_ins()->set_qz(q.z());
    }
    storage::LidarScan scan;
    for (const auto& p : frames[k].scan) scan.xyz.push_back(p.cast<float>());
    scan.time_offset = frames[k].offsets;
    ASSERT_TRUE(storage::PackLidarScan(scan, f.mutable_points()).ok());
    ASSERT_TRUE((*w)->WriteFrame(f).ok());
  }
  ASSERT_TRUE((*w)->Close().ok());
}

std::vector<SimFrame> StreetFrames(int n, const Pose& T_vs, double range = 30.0, double spacing = 0.2) {
  std::vector<SimFrame> out;
  for (const Pose& T : testing::DrivePoses(n)) {
    SimFrame f;
    f.T_local_vehicle = T;
    f.scan = testing::ScanFrom(T * T_vs, 700 + static_cast<unsigned>(out.size()), range, spacing);
    out.push_back(f);
  }
  return out;
}

MapBuildConfig Fast() {
  MapBuildConfig c;
  c.sync = false;
  c.overwrite = true;
  return c;
}

std::map<core::TileKey, core::Tile> LoadAll(const std::string& dir) {
  auto m = MapDir::Open(dir);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  std::map<core::TileKey, core::Tile> out;
  if (!m.ok()) return out;
  auto tiles = m->LoadAllTiles();
  EXPECT_TRUE(tiles.ok());
  for (auto& t : *tiles) out.emplace(t.key(), std::move(t));
  return out;
}

// Per layer: fraction of cells of `a` found in `b` with the same count, and over those the largest
// and the average difference of the means.
struct CellDiff {
  double matched = 0.0;
  double max_mean_diff = 0.0;
  double mean_mean_diff = 0.0;
};
CellDiff Compare(const std::map<core::TileKey, core::Tile>& a, const std::map<core::TileKey, core::Tile>& b,
                 size_t layer) {
  CellDiff d;
  size_t total = 0, same = 0, common = 0;
  for (const auto& [k, ta] : a) {
    auto it = b.find(k);
    for (const auto& c : ta.SortedCells(layer)) {
      ++total;
      const core::VoxelStats* s = it == b.end() ? nullptr : it->second.FindStats(layer, c.key);
      if (!s) continue;
      if (s->count != c.stats.count) continue;
      ++common;
      ++same;
      const double diff = (s->Mean() - c.stats.Mean()).norm();
      d.max_mean_diff = std::max(d.max_mean_diff, diff);
      d.mean_mean_diff += diff;
    }
  }
  d.matched = total ? static_cast<double>(same) / static_cast<double>(total) : 0.0;
  d.mean_mean_diff = common ? d.mean_mean_diff / static_cast<double>(common) : 0.0;
  return d;
}

TEST(MapBuild, TilesEqualTheTransformedPointsInsertedDirectly) {
  testing::TempDir tmp;
  const LogSpec spec;
  const auto frames = StreetFrames(6, spec.T_vehicle_sensor);
  WriteLog(tmp.path() + "/log.hdlog", frames, spec);
  auto r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/map", Fast());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->pose_source, PoseSource::kLog);
  EXPECT_EQ(r->map_id, "street-map");
  EXPECT_EQ(r->job_id, "drive-7");
  EXPECT_EQ(r->frame, "street_world");
  EXPECT_EQ(r->frames_used, 6u);
  ASSERT_EQ(r->poses.size(), 6u);
  std::map<core::TileKey, core::Tile> reference;
  uint64_t points = 0;
  for (const auto& f : frames) {
    core::Points map_pts;
    for (const auto& p : f.scan) map_pts.push_back(f.T_local_vehicle * (spec.T_vehicle_sensor * p));
    core::InsertIntoTiles(map_pts, "drive-7", core::TileConfig{}, &reference);
    points += map_pts.size();
  }
  EXPECT_EQ(r->points_inserted, points);
  const auto built = LoadAll(tmp.path() + "/map");
  ASSERT_EQ(built.size(), reference.size());
  EXPECT_EQ(r->tiles, reference.size());
  for (size_t layer = 0; layer < 2; ++layer) {
    const CellDiff d = Compare(reference, built, layer);
    EXPECT_GT(d.matched, 0.999) << layer;  // a point exactly on a voxel face may round either way
    EXPECT_LT(d.max_mean_diff, 1e-9) << layer;
  }
  for (const auto& [k, t] : built) EXPECT_EQ(t.provenance().size(), 1u);
  uint64_t observations = 0;
  for (const auto& [k, t] : built) observations += t.provenance().at("drive-7");
  EXPECT_EQ(observations, points);  // one observation per inserted point
}

TEST(MapBuild, BoundedMemorySpillsButBuildsTheSameMap) {
  testing::TempDir tmp;
  const LogSpec spec;
  WriteLog(tmp.path() + "/log.hdlog", StreetFrames(5, spec.T_vehicle_sensor), spec);
  MapBuildConfig c = Fast();
  c.tiles.tile_size = 8;  // small tiles: many of them
  auto big = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/big", c);
  ASSERT_TRUE(big.ok()) << big.status().ToString();
  c.max_resident_tiles = 3;
  auto small = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/small", c);
  ASSERT_TRUE(small.ok()) << small.status().ToString();
  EXPECT_GT(big->tiles, 20u);
  EXPECT_LE(small->peak_resident_tiles, 3u);  // no refinement: inserts fill one tile at a time
  EXPECT_GT(small->tile_spills, 0u);
  EXPECT_GT(small->tile_reloads, 0u);
  const auto a = LoadAll(tmp.path() + "/big"), b = LoadAll(tmp.path() + "/small");
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [k, t] : a) EXPECT_TRUE(t.Equals(b.at(k))) << TileFileName(k);
}

TEST(MapBuild, GnssInsPosesGiveTheSameMapAsLoggedPoses) {
  testing::TempDir tmp;
  LogSpec pose_spec;
  const auto frames = StreetFrames(5, pose_spec.T_vehicle_sensor);
  WriteLog(tmp.path() + "/pose.hdlog", frames, pose_spec);
  LogSpec gnss_spec = pose_spec;
  gnss_spec.with_pose = false;
  gnss_spec.with_gnss = true;
  gnss_spec.no_fix = {3};
  WriteLog(tmp.path() + "/gnss.hdlog", frames, gnss_spec);

  auto a = BuildMapFromLog(tmp.path() + "/pose.hdlog", tmp.path() + "/a", Fast());
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  MapBuildConfig c = Fast();
  c.projector = testing::FixtureWorld();
  auto b = BuildMapFromLog(tmp.path() + "/gnss.hdlog", tmp.path() + "/b", c);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  EXPECT_EQ(b->pose_source, PoseSource::kGnss);
  EXPECT_EQ(b->frames_skipped, 1u);  // frame 3 has no fix
  EXPECT_EQ(b->frames_used, 4u);
  for (const auto& p : b->poses) {
    EXPECT_LT(testing::TransErr(p.pose, frames[p.index].T_local_vehicle), 1e-6) << p.index;
    EXPECT_LT(testing::RotErrDeg(p.pose, frames[p.index].T_local_vehicle), 1e-6) << p.index;
  }
  // Same map without frame 3: rebuild the pose log without it for the comparison.
  std::vector<SimFrame> without3 = frames;
  without3.erase(without3.begin() + 3);
  WriteLog(tmp.path() + "/pose4.hdlog", without3, pose_spec);
  auto a4 = BuildMapFromLog(tmp.path() + "/pose4.hdlog", tmp.path() + "/a4", Fast());
  ASSERT_TRUE(a4.ok());
  const auto ta = LoadAll(tmp.path() + "/a4"), tb = LoadAll(tmp.path() + "/b");
  const CellDiff d = Compare(ta, tb, 1);
  EXPECT_GT(d.matched, 0.999);
  EXPECT_LT(d.max_mean_diff, 1e-5);
  auto mb = MapDir::Open(tmp.path() + "/b");
  ASSERT_TRUE(mb.ok());
  EXPECT_EQ(mb->info().projector, testing::FixtureWorld());

  // Without a projector the map frame is LocalCartesian at the first fix.
  auto d2 = BuildMapFromLog(tmp.path() + "/gnss.hdlog", tmp.path() + "/c", Fast());
  ASSERT_TRUE(d2.ok()) << d2.status().ToString();
  EXPECT_EQ(d2->projector.projector_type, core::ProjectorType::kLocalCartesian);
  auto proj = core::MapProjector::Create(testing::FixtureWorld());
  auto first = proj->Reverse(frames[0].T_local_vehicle * pose_spec.T_vehicle_gnss.translation());
  EXPECT_NEAR(d2->projector.map_origin.latitude_deg, first->lat_deg, 1e-12);
  EXPECT_NEAR(d2->projector.map_origin.longitude_deg, first->lon_deg, 1e-12);
  // The antenna of frame 0 sits at that origin.
  EXPECT_LT((d2->poses[0].pose * pose_spec.T_vehicle_gnss.translation()).norm(), 1e-6);
}

// Constant-twist motion interpolation, written independently of the builder: rotation angle and
// translation scale with the fraction of the frame interval.
Pose InterpolateMotion(const Pose& delta, double s) {
  const Eigen::AngleAxisd aa(delta.linear());
  Pose T = Pose::Identity();
  T.linear() = Eigen::AngleAxisd(aa.angle() * s, aa.axis()).toRotationMatrix();
  T.translation() = delta.translation() * s;
  return T;
}

TEST(MapBuild, DeskewUsesTheVehicleMotionDuringTheSweep) {
  testing::TempDir tmp;
  LogSpec spec;
  // 20 m/s and 3°/frame: the vehicle moves 2 m during one 0.1 s sweep.
  const Pose delta = core::PoseFromXyzRpy(2.0, 0.0, 0.0, 0.0, 0.0, 3 * kDeg);
  std::vector<SimFrame> frames;
  std::map<core::TileKey, core::Tile> truth;
  Pose T = core::PoseFromXyzRpy(-8, 0, 0, 0, 0, 0);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.0f, 0.0999f);
  for (int k = 0; k < 5; ++k) {
    SimFrame f;
    f.T_local_vehicle = T;
    const core::Points world = testing::ScanFrom(core::Pose::Identity(), 800 + k, 1e9);  // scene points, world frame
    core::Points used;
    for (const auto& pw : world) {
      if ((pw - T.translation()).norm() > 30.0) continue;
      const float tau = u(rng);
      const Pose T_w_s = T * InterpolateMotion(delta, tau / 0.1) * spec.T_vehicle_sensor;
      f.scan.push_back((T_w_s.inverse() * pw).cast<float>().cast<double>());
      f.offsets.push_back(tau);
      used.push_back(pw);
    }
    core::InsertIntoTiles(used, "drive-7", core::TileConfig{}, &truth);
    frames.push_back(f);
    T = T * delta;
  }
  WriteLog(tmp.path() + "/log.hdlog", frames, spec);
  auto a = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/deskewed", Fast());
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_EQ(a->frames_deskewed, 5u);  // the last frame extrapolates the previous motion
  MapBuildConfig c = Fast();
  c.deskew = false;
  auto b = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/raw", c);
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(b->frames_deskewed, 0u);
  const CellDiff good = Compare(truth, LoadAll(tmp.path() + "/deskewed"), 1);
  const CellDiff bad = Compare(truth, LoadAll(tmp.path() + "/raw"), 1);
  EXPECT_GT(good.matched, 0.998);  // float sensor coordinates: a point on a voxel face may flip
  EXPECT_LT(good.mean_mean_diff, 1e-5);
  EXPECT_LT(bad.matched, 0.5);
}

TEST(MapBuild, RefinementRecoversPerturbedPoses) {
  testing::TempDir tmp;
  LogSpec spec;
  const auto frames = StreetFrames(7, spec.T_vehicle_sensor);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> ut(-0.3, 0.3), ur(-1.5, 1.5);
  spec.logged.push_back(frames[0].T_local_vehicle);
  for (size_t k = 1; k < frames.size(); ++k) {
    const Pose noise = core::PoseFromXyzRpy(ut(rng), ut(rng), 0.3 * ut(rng), 0.2 * ur(rng) * kDeg, 0.2 * ur(rng) * kDeg,
                                            ur(rng) * kDeg);
    spec.logged.push_back(frames[k].T_local_vehicle * noise);
  }
  WriteLog(tmp.path() + "/log.hdlog", frames, spec);
  MapBuildConfig c = Fast();
  c.refine = true;
  auto r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/map", c);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->refine_attempted, 6u);
  EXPECT_EQ(r->refine_accepted, 6u);
  ASSERT_EQ(r->poses.size(), 7u);
  double prior_err = 0, refined_err = 0;
  for (const auto& p : r->poses) {
    const Pose& truth = frames[p.index].T_local_vehicle;
    prior_err += testing::TransErr(p.prior, truth);
    refined_err += testing::TransErr(p.pose, truth);
    // Within the NDT issue's tolerance (5 cm / 0.4°). On this synthetic street NDT (1 m cells,
    // 0.5 m source voxels) settles 2-4 cm off along the street even against a dense map of the
    // true surfaces, so this is the engine's accuracy here, not the builder's.
    EXPECT_LT(testing::TransErr(p.pose, truth), 0.05) << p.index;
    EXPECT_LT(testing::RotErrDeg(p.pose, truth), 0.2) << p.index;
    EXPECT_EQ(p.refined, p.index > 0);
  }
  EXPECT_LT(refined_err, 0.2 * prior_err);
  // Without refinement the priors are used as they are.
  auto plain = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/plain", Fast());
  ASSERT_TRUE(plain.ok());
  for (const auto& p : plain->poses) EXPECT_TRUE(p.pose.isApprox(p.prior, 0.0)) << p.index;
}

TEST(MapBuild, GnssRefinementPredictsWithOdometryNotTheNoisyFix) {
  testing::TempDir tmp;
  LogSpec spec;
  spec.with_pose = false;
  spec.with_gnss = true;
  spec.gnss_noise_m = 2.5;  // beyond the 2 m refinement gate: predicting from the fix would fail
  spec.odometry = true;
  const auto frames = StreetFrames(8, spec.T_vehicle_sensor);
  WriteLog(tmp.path() + "/log.hdlog", frames, spec);
  MapBuildConfig c = Fast();
  c.projector = testing::FixtureWorld();
  c.refine = true;
  auto r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/map", c);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->pose_source, PoseSource::kGnss);
  EXPECT_EQ(r->refine_accepted, 7u);
  EXPECT_EQ(r->refine_reanchored, 0u);
  ASSERT_EQ(r->poses.size(), 8u);
  // Relative to the first frame (the map is anchored there, at its fix), every pose is right to
  // the NDT's accuracy, while the fixes scatter by metres.
  const Pose anchor = r->poses[0].pose * frames[0].T_local_vehicle.inverse();
  double worst_fix = 0;
  for (size_t k = 1; k < 8; ++k) {
    const Pose truth = anchor * frames[k].T_local_vehicle;
    EXPECT_LT(testing::TransErr(r->poses[k].pose, truth), 0.05) << k;
    EXPECT_LT(testing::RotErrDeg(r->poses[k].pose, truth), 0.2) << k;
    worst_fix = std::max(worst_fix, testing::TransErr(r->poses[k].prior, frames[k].T_local_vehicle));
  }
  EXPECT_GT(worst_fix, 2.0);
}

// A stationary vehicle looking at a wall (x = 20.05 m, map frame) for 5 frames; a board in
// front of it (x = 10.05 m) stands there only in the last two frames.
std::vector<SimFrame> WallFrames(const Pose& T_vs) {
  std::vector<SimFrame> out;
  const Pose T_map_sensor = T_vs;  // the vehicle stands at the origin
  for (int k = 0; k < 5; ++k) {
    SimFrame f;
    f.T_local_vehicle = Pose::Identity();
    core::Points map_pts;
    for (int iy = -40; iy <= 40; ++iy)
      for (int iz = 2; iz <= 32; ++iz) map_pts.emplace_back(20.05, iy * 0.1, iz * 0.1);
    if (k >= 3) {
      for (int iy = -4; iy <= 4; ++iy)
        for (int iz = 13; iz <= 21; ++iz) map_pts.emplace_back(10.05, iy * 0.1, iz * 0.1);
    }
    for (const auto& p : map_pts) f.scan.push_back(T_map_sensor.inverse() * p);
    out.push_back(f);
  }
  return out;
}

core::EvidenceCell EvidenceAt(const std::map<core::TileKey, core::Tile>& tiles, const Vec3& p) {
  const core::VoxelKey k(static_cast<int>(std::floor(p.x() / 0.5)), static_cast<int>(std::floor(p.y() / 0.5)),
                         static_cast<int>(std::floor(p.z() / 0.5)));
  const core::TileKey tk = core::TileGrid(64.0).KeyOf(p);
  auto it = tiles.find(tk);
  if (it == tiles.end()) return {};
  const core::EvidenceCell* c = it->second.FindEvidence(k);
  return c ? *c : core::EvidenceCell{};
}

TEST(MapBuild, EvidenceHitsOnTheWallMissesInFrontOfIt) {
  testing::TempDir tmp;
  const LogSpec spec;  // sensor at (0.8, 0.1, 1.7)
  WriteLog(tmp.path() + "/log.hdlog", WallFrames(spec.T_vehicle_sensor), spec);
  const int64_t t_last = testing::kFixtureT0 + 4 * 100000000LL;
  const Vec3 wall(20.25, 0.25, 1.75), board(10.25, 0.25, 1.75), free_space(5.25, 0.25, 1.75),
      before_wall(19.75, 0.25, 1.75), behind_wall(22.25, 0.25, 1.75);

  // Default: misses only where the map has points (the wall and the board).
  auto r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/map", Fast());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  auto tiles = LoadAll(tmp.path() + "/map");
  core::EvidenceCell c = EvidenceAt(tiles, wall);
  EXPECT_EQ(c.hits, 5u);  // once per frame, however many points
  EXPECT_EQ(c.misses, 0u);
  EXPECT_EQ(c.last_observed_ns, t_last);
  // The board: hit by the last two frames, seen through by the first three (before its first hit).
  c = EvidenceAt(tiles, board);
  EXPECT_EQ(c.hits, 2u);
  EXPECT_EQ(c.misses, 3u);
  EXPECT_EQ(c.last_observed_ns, t_last);
  EXPECT_EQ(EvidenceAt(tiles, free_space).misses, 0u);  // no map points there
  EXPECT_EQ(EvidenceAt(tiles, behind_wall).misses, 0u);
  EXPECT_GT(r->evidence_hits, 0u);
  EXPECT_GT(r->evidence_misses, 0u);
  EXPECT_GT(r->evidence_rays, 0u);
  EXPECT_GT(r->evidence_cells, 0u);

  // Misses everywhere: the free space in front of the wall too, but not the cell just before it
  // (skipped: grazing) and nothing behind the wall.
  MapBuildConfig all = Fast();
  all.evidence_misses_near_points = false;
  r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/all", all);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  tiles = LoadAll(tmp.path() + "/all");
  c = EvidenceAt(tiles, free_space);
  EXPECT_EQ(c.hits, 0u);
  EXPECT_EQ(c.misses, 5u);
  EXPECT_EQ(c.last_observed_ns, t_last);
  EXPECT_EQ(EvidenceAt(tiles, before_wall).misses, 0u);
  EXPECT_EQ(EvidenceAt(tiles, behind_wall).misses, 0u);
  EXPECT_EQ(EvidenceAt(tiles, behind_wall).hits, 0u);
  EXPECT_EQ(EvidenceAt(tiles, wall).hits, 5u);
  EXPECT_EQ(EvidenceAt(tiles, wall).misses, 0u);
  // Without skipped cells and hit clearance the cell before the wall is seen through by the ray
  // to the wall cell; with either it is not.
  all.evidence_skip_cells = 0;
  all.evidence_hit_clearance_cells = 0;
  r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/all0", all);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(EvidenceAt(LoadAll(tmp.path() + "/all0"), before_wall).misses, 5u);
  all.evidence_hit_clearance_cells = 1;
  r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/all1", all);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(EvidenceAt(LoadAll(tmp.path() + "/all1"), before_wall).misses, 0u);
  EXPECT_EQ(EvidenceAt(LoadAll(tmp.path() + "/all1"), free_space).misses, 5u);
  // Rays truncated before the board: no misses there, no hit at the end, but the wall is still hit.
  all.evidence_max_range_m = 8.0;
  r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/short", all);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  tiles = LoadAll(tmp.path() + "/short");
  EXPECT_EQ(EvidenceAt(tiles, board).misses, 0u);
  EXPECT_EQ(EvidenceAt(tiles, free_space).misses, 5u);
  EXPECT_EQ(EvidenceAt(tiles, wall).hits, 5u);

  // Off: an empty evidence layer, the same NDT layers.
  MapBuildConfig off = Fast();
  off.evidence = false;
  r = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/off", off);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->evidence_cells, 0u);
  const auto with = LoadAll(tmp.path() + "/map"), without = LoadAll(tmp.path() + "/off");
  ASSERT_EQ(with.size(), without.size());
  for (const auto& [k, t] : without) {
    EXPECT_EQ(t.NumEvidence(), 0u);
    for (size_t l = 0; l < t.num_layers(); ++l) EXPECT_EQ(t.NumCells(l), with.at(k).NumCells(l));
  }
}

TEST(MapBuild, EvidenceIsDeterministicAndIndependentOfSpilling) {
  testing::TempDir tmp;
  const LogSpec spec;
  WriteLog(tmp.path() + "/log.hdlog", StreetFrames(5, spec.T_vehicle_sensor), spec);
  MapBuildConfig c = Fast();
  c.tiles.tile_size = 8;
  auto a = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/a", c);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  auto b = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/b", c);
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  c.max_resident_tiles = 2;
  auto small = BuildMapFromLog(tmp.path() + "/log.hdlog", tmp.path() + "/small", c);
  ASSERT_TRUE(small.ok()) << small.status().ToString();
  EXPECT_LE(small->peak_resident_tiles, 2u);
  EXPECT_GT(small->tile_spills, 0u);
  EXPECT_GT(a->evidence_cells, 1000u);
  EXPECT_GT(a->evidence_misses, 0u);
  EXPECT_EQ(a->evidence_hits, b->evidence_hits);
  EXPECT_EQ(a->evidence_misses, small->evidence_misses);
  const auto ta = LoadAll(tmp.path() + "/a"), tb = LoadAll(tmp.path() + "/b"), ts = LoadAll(tmp.path() + "/small");
  ASSERT_EQ(ta.size(), tb.size());
  ASSERT_EQ(ta.size(), ts.size());
  size_t evidence = 0;
  for (const auto& [k, t] : ta) {
    EXPECT_TRUE(t.Equals(tb.at(k))) << TileFileName(k);
    EXPECT_TRUE(t.Equals(ts.at(k))) << TileFileName(k);
    evidence += t.NumEvidence();
  }
  EXPECT_EQ(evidence, a->evidence_cells);
  // The tile files themselves are the same bytes.
  for (const auto& [k, t] : ta) {
    EXPECT_EQ(testing::ReadFileText(tmp.path() + "/a/tiles/" + TileFileName(k)),
              testing::ReadFileText(tmp.path() + "/b/tiles/" + TileFileName(k)))
        << TileFileName(k);
  }
}

TEST(MapBuild, BadInput) {
  testing::TempDir tmp;
  LogSpec spec;
  const auto frames = StreetFrames(3, spec.T_vehicle_sensor);
  const std::string log = tmp.path() + "/log.hdlog";
  WriteLog(log, frames, spec);
  const std::string out = tmp.path() + "/map";
  // Missing log.
  EXPECT_EQ(BuildMapFromLog(tmp.path() + "/none.hdlog", out, Fast()).status().code(), StatusCode::kNotFound);
  // A corrupt log: the reader's DATA_LOSS with chunk and offset, and no map.yaml.
  std::string bytes = testing::ReadFileText(log);
  bytes[bytes.size() / 2] ^= 0x5a;
  testing::WriteText(tmp.path() + "/bad.hdlog", bytes);
  Status s = BuildMapFromLog(tmp.path() + "/bad.hdlog", out, Fast()).status();
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("chunk"), std::string::npos) << s.ToString();
  EXPECT_FALSE(fs::exists(out + "/map.yaml"));
  // Truncated.
  testing::WriteText(tmp.path() + "/short.hdlog", bytes.substr(0, bytes.size() - 100));
  EXPECT_EQ(BuildMapFromLog(tmp.path() + "/short.hdlog", out, Fast()).status().code(), StatusCode::kDataLoss);
  EXPECT_FALSE(fs::exists(out + "/map.yaml"));
  // Poses requested from GNSS, but the log has none; log poses requested from a GNSS-only log.
  MapBuildConfig c = Fast();
  c.pose_source = PoseSource::kGnss;
  s = BuildMapFromLog(log, out, c).status();
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("no GNSS fix"), std::string::npos) << s.ToString();
  LogSpec gnss = spec;
  gnss.with_pose = false;
  gnss.with_gnss = true;
  WriteLog(tmp.path() + "/gnss.hdlog", frames, gnss);
  c.pose_source = PoseSource::kLog;
  s = BuildMapFromLog(tmp.path() + "/gnss.hdlog", out, c).status();
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("no T_local_vehicle"), std::string::npos) << s.ToString();
  // Bad config values.
  c = Fast();
  c.voxel_m = -1;
  EXPECT_EQ(BuildMapFromLog(log, out, c).status().code(), StatusCode::kInvalidArgument);
  c = Fast();
  c.tiles.ndt_resolutions = {3.0};
  EXPECT_EQ(BuildMapFromLog(log, out, c).status().code(), StatusCode::kInvalidArgument);
  c = Fast();
  c.evidence_max_range_m = 0;
  EXPECT_EQ(BuildMapFromLog(log, out, c).status().code(), StatusCode::kInvalidArgument);
  c.evidence_max_range_m = 1000;  // > 300 cells
  EXPECT_EQ(BuildMapFromLog(log, out, c).status().code(), StatusCode::kInvalidArgument);
  c = Fast();
  c.evidence_skip_cells = -1;
  EXPECT_EQ(BuildMapFromLog(log, out, c).status().code(), StatusCode::kInvalidArgument);
  c = Fast();
  c.evidence_hit_clearance_cells = 4;
  EXPECT_EQ(BuildMapFromLog(log, out, c).status().code(), StatusCode::kInvalidArgument);
  c.evidence_skip_cells = -1;
  c.evidence = false;  // the evidence fields are not used then
  EXPECT_TRUE(BuildMapFromLog(log, out, c).ok());
  // An existing map is kept unless overwriting.
  ASSERT_TRUE(BuildMapFromLog(log, out, Fast()).ok());
  c = Fast();
  c.overwrite = false;
  EXPECT_EQ(BuildMapFromLog(log, out, c).status().code(), StatusCode::kAlreadyExists);
  EXPECT_TRUE(MapDir::Open(out).ok());
}

}  // namespace
}  // namespace hdmap::tools
