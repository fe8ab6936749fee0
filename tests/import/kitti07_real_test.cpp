// Issue 5's "done when" on real data: the 5 KITTI 07 keyframes of ../shared/data/real with their
// graph.txt poses → a drive log (sequence importer) → a map directory (map build) → loaded back,
// and each keyframe scan (0.5 m voxels) registered against the map from its pose perturbed by
// 0.5 m and 2° comes back to the pose within the NDT issue's tolerance (5 cm / 0.4°). Skipped when
// the data folder is absent. The data is KITTI's (CC BY-NC-SA): it is read in place, never copied.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "hdmap/tools/import/autoware.hpp"
#include "hdmap/tools/import/importers.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "import_fixtures.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using core::Pose;
using testing::kDeg;

constexpr double kTolM = 0.05, kTolDeg = 0.4;

struct Keyframes {
  std::string dir;
  std::vector<Pose> graph;  // T_world_velodyne per keyframe
};

// graph.txt: `vN x y z qx qy qz qw` per keyframe.
Keyframes ReadGraph(const std::string& dir) {
  Keyframes k;
  k.dir = dir;
  std::ifstream in(dir + "/graph.txt");
  std::string id;
  double x, y, z, qx, qy, qz, qw;
  while (in >> id >> x >> y >> z >> qx >> qy >> qz >> qw) {
    std::string want(1, 'v');
    want.append(std::to_string(k.graph.size()));
    EXPECT_EQ(id, want);
    auto T = PoseFromQuaternion(x, y, z, qx, qy, qz, qw);
    EXPECT_TRUE(T.ok());
    k.graph.push_back(*T);
  }
  return k;
}

std::string ScanPath(const Keyframes& k, size_t i) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "%06zu", i);
  return k.dir + "/" + buf + "/points.bin";
}

// graph.txt → TUM (t = 0.1 s per keyframe) and links to the scans, then import + build.
std::string BuildMap(const Keyframes& k, const std::string& tmp, bool refine, MapBuildSummary* summary) {
  const std::string clouds = tmp + "/clouds";
  fs::create_directories(clouds);
  std::vector<StampedPose> tum;
  for (size_t i = 0; i < k.graph.size(); ++i) {
    std::error_code ec;
    fs::create_symlink(ScanPath(k, i), clouds + "/" + std::to_string(i) + ".bin", ec);
    StampedPose p;
    p.has_time = true;
    p.t_ns = static_cast<int64_t>(i) * 100000000LL;
    p.T = k.graph[i];
    tum.push_back(p);
  }
  EXPECT_TRUE(WriteTumPoses(tmp + "/graph.tum", tum).ok());
  SequenceImportOptions so;
  so.clouds_dir = clouds;
  so.poses_file = tmp + "/graph.tum";
  so.bin_fields = BinFields::kXyz;  // gtsam_points stripped the intensity: 12-byte records
  so.local_frame = "kitti07_graph";
  so.log.log_id = "kitti07-keyframes";
  so.log.sensor_model = "Velodyne HDL-64E";
  so.log.sync = false;
  so.log.overwrite = true;
  auto imp = ImportSequence(so, tmp + "/kitti07.hdlog");
  EXPECT_TRUE(imp.ok()) << imp.status().ToString();
  EXPECT_EQ(imp->frames, k.graph.size());
  MapBuildConfig bc;
  bc.refine = refine;
  bc.sync = false;
  bc.overwrite = true;
  const std::string out = tmp + (refine ? "/map_refined" : "/map");
  auto built = BuildMapFromLog(tmp + "/kitti07.hdlog", out, bc);
  EXPECT_TRUE(built.ok()) << built.status().ToString();
  *summary = *built;
  return out;
}

struct Registered {
  double trans_m, rot_deg;
  bool converged;
  Pose T;
};

// Registers every keyframe against the map directory from `truth[i]` perturbed by each offset.
std::vector<std::vector<Registered>> RegisterBack(const Keyframes& k, const std::string& map_dir,
                                                  const std::vector<Pose>& truth, const std::vector<Pose>& offsets) {
  auto m = MapDir::Open(map_dir);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  auto tiles = m->LoadAllTiles();
  EXPECT_TRUE(tiles.ok());
  std::vector<const core::Tile*> ptrs;
  for (const auto& t : *tiles) ptrs.push_back(&t);
  auto pyramid = NdtPyramidFromTiles(ptrs);
  EXPECT_TRUE(pyramid.ok()) << pyramid.status().ToString();
  std::vector<std::vector<Registered>> out;
  CloudReadOptions ro;
  ro.bin_fields = BinFields::kXyz;
  for (size_t i = 0; i < k.graph.size(); ++i) {
    auto cloud = ReadCloud(ScanPath(k, i), ro);
    EXPECT_TRUE(cloud.ok());
    const core::Points scan = core::VoxelDownsample(cloud->points, 0.5);
    out.emplace_back();
    for (const Pose& off : offsets) {
      auto a = core::Align(*pyramid, scan, truth[i] * off);
      EXPECT_TRUE(a.ok());
      out.back().push_back({testing::TransErr(a->transform, truth[i]), testing::RotErrDeg(a->transform, truth[i]),
                            a->converged, a->transform});
    }
  }
  return out;
}

std::vector<Pose> Offsets() {
  // 0.5 m and 2° in different directions (translation in the scan frame, yaw about its z).
  return {core::PoseFromXyzRpy(0.5, 0, 0, 0, 0, 2 * kDeg), core::PoseFromXyzRpy(0, -0.5, 0, 0, 0, -2 * kDeg),
          core::PoseFromXyzRpy(-0.35, 0.35, 0.0, 2 * kDeg, 0, 0), core::PoseFromXyzRpy(0.3, 0.3, 0.26, 0, 2 * kDeg, 0)};
}

TEST(Kitti07Real, MapFromKeyframesRegistersItsOwnScansBack) {
  const std::string real = testing::RealDataDir();
  if (real.empty()) GTEST_SKIP() << "../shared/data/real not present";
  const Keyframes k = ReadGraph(real + "/koide3_gtsam_points/kitti_07_dump");
  ASSERT_EQ(k.graph.size(), 5u);
  testing::TempDir tmp;
  MapBuildSummary sum;
  const std::string map = BuildMap(k, tmp.path(), /*refine=*/false, &sum);
  EXPECT_EQ(sum.frames_used, 5u);
  std::printf("KITTI 07 map: %zu tiles, cells 2 m %llu, 1 m %llu, %llu bytes\n", sum.tiles,
              static_cast<unsigned long long>(sum.cells_per_layer[0]),
              static_cast<unsigned long long>(sum.cells_per_layer[1]), static_cast<unsigned long long>(sum.tile_bytes));
  const auto res = RegisterBack(k, map, k.graph, Offsets());
  for (size_t i = 0; i < res.size(); ++i) {
    double worst_t = 0, worst_r = 0;
    for (const auto& r : res[i]) {
      EXPECT_TRUE(r.converged) << "keyframe " << i;
      EXPECT_LT(r.trans_m, kTolM) << "keyframe " << i;
      EXPECT_LT(r.rot_deg, kTolDeg) << "keyframe " << i;
      worst_t = std::max(worst_t, r.trans_m);
      worst_r = std::max(worst_r, r.rot_deg);
    }
    std::printf("keyframe %zu: worst of %zu starts (0.5 m, 2 deg): %.4f m, %.4f deg\n", i, res[i].size(), worst_t,
                worst_r);
  }

  // The same map through Autoware's format and back (sigma points of the 1 m layer): the cells
  // that survive intact, and the keyframes still register within tolerance.
  AutowareExportOptions eo;
  eo.sync = false;
  auto ex = ExportAutowareMap(map, tmp.path() + "/autoware", eo);
  ASSERT_TRUE(ex.ok()) << ex.status().ToString();
  AutowareImportOptions io;
  io.sync = false;
  auto im = ImportAutowareMap(tmp.path() + "/autoware", tmp.path() + "/back", io);
  ASSERT_TRUE(im.ok()) << im.status().ToString();
  auto a = MapDir::Open(map), b = MapDir::Open(tmp.path() + "/back");
  ASSERT_TRUE(a.ok() && b.ok());
  size_t total = 0, intact = 0;
  for (const auto& e : a->tiles()) {
    auto ta = a->LoadTile(e.key);
    auto tb = b->LoadTile(e.key);
    ASSERT_TRUE(ta.ok() && tb.ok());
    for (const auto& c : ta->SortedCells(1)) {
      if (c.stats.count < 6) continue;
      ++total;
      const core::VoxelStats* s = tb->FindStats(1, c.key);
      intact += s && s->count == 8 && (s->Mean() - c.stats.Mean()).norm() < 1e-4;
    }
  }
  std::printf("Autoware round trip of the KITTI 07 map: %zu of %zu cells (count >= 6) intact (%.1f%%)\n", intact, total,
              100.0 * static_cast<double>(intact) / static_cast<double>(total));
  // Sparse keyframe cells (a few scan-line segments each) often have no 8-point set with their
  // covariance inside the voxel, so fewer survive intact than on the synthetic street (58% measured
  // here; a guard against regressions, not a target). What matters is below: registration.
  EXPECT_GT(static_cast<double>(intact) / static_cast<double>(total), 0.5);
  const auto back = RegisterBack(k, tmp.path() + "/back", k.graph, Offsets());
  double diff_t = 0, diff_r = 0;
  for (size_t i = 0; i < back.size(); ++i) {
    for (size_t j = 0; j < back[i].size(); ++j) {
      diff_t = std::max(diff_t, testing::TransErr(back[i][j].T, res[i][j].T));
      diff_r = std::max(diff_r, testing::RotErrDeg(back[i][j].T, res[i][j].T));
    }
  }
  std::printf("re-imported vs original map, same starts: results differ by at most %.4f m, %.4f deg\n", diff_t, diff_r);
  EXPECT_LT(diff_t, 0.01);
  EXPECT_LT(diff_r, 0.05);
  for (size_t i = 0; i < back.size(); ++i) {
    double worst_t = 0, worst_r = 0;
    for (const auto& r : back[i]) {
      EXPECT_LT(r.trans_m, kTolM) << "keyframe " << i << " (re-imported map)";
      EXPECT_LT(r.rot_deg, kTolDeg) << "keyframe " << i << " (re-imported map)";
      worst_t = std::max(worst_t, r.trans_m);
      worst_r = std::max(worst_r, r.rot_deg);
    }
    std::printf("keyframe %zu against the re-imported map: worst %.4f m, %.4f deg\n", i, worst_t, worst_r);
  }
}

TEST(Kitti07Real, RefinedMapRegistersItsOwnScansAtItsRefinedPoses) {
  const std::string real = testing::RealDataDir();
  if (real.empty()) GTEST_SKIP() << "../shared/data/real not present";
  const Keyframes k = ReadGraph(real + "/koide3_gtsam_points/kitti_07_dump");
  testing::TempDir tmp;
  MapBuildSummary sum;
  const std::string map = BuildMap(k, tmp.path(), /*refine=*/true, &sum);
  EXPECT_EQ(sum.refine_attempted, 4u);
  EXPECT_EQ(sum.refine_accepted, 4u);
  std::vector<Pose> refined;
  for (const auto& p : sum.poses) {
    refined.push_back(p.pose);
    // Scan-to-map refinement moves the graph poses by centimetres only (they agree with the scans).
    EXPECT_LT(testing::TransErr(p.pose, k.graph[p.index]), 0.1) << p.index;
    EXPECT_LT(testing::RotErrDeg(p.pose, k.graph[p.index]), 0.5) << p.index;
    std::printf("keyframe %llu: refined pose - graph pose: %.4f m, %.4f deg\n",
                static_cast<unsigned long long>(p.index), testing::TransErr(p.pose, k.graph[p.index]),
                testing::RotErrDeg(p.pose, k.graph[p.index]));
  }
  const auto res = RegisterBack(k, map, refined, Offsets());
  for (size_t i = 0; i < res.size(); ++i) {
    for (const auto& r : res[i]) {
      EXPECT_LT(r.trans_m, kTolM) << "keyframe " << i;
      EXPECT_LT(r.rot_deg, kTolDeg) << "keyframe " << i;
    }
  }
}

}  // namespace
}  // namespace hdmap::tools
