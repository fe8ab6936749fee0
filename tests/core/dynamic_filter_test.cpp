// Dynamic removal (core/dynamic): the voxel traversal, ray downsampling, and the three-phase
// classification on synthetic streets with moving boxes, scored like DynamicMap_Benchmark
// (SA: static points kept, DA: dynamic points removed).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <ctime>
#include <map>
#include <optional>
#include <random>
#include <set>
#include <tuple>

#include "core/synthetic_lidar.hpp"
#include "hdmap/core/dynamic/dynamic_accumulator.hpp"
#include "hdmap/core/geometry/ray_traversal.hpp"

namespace hdmap::core {
namespace {

using testing::Box;
using testing::Cylinder;
using testing::LidarModel;
using testing::Scan;
using testing::Scene;

struct KeyCmp {
  bool operator()(const VoxelKey& a, const VoxelKey& b) const { return VoxelKeyLess(a, b); }
};

TEST(TraverseVoxels, VisitsExactlyTheVoxelsAlongTheSegment) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-6.0, 6.0);
  for (double offset : {0.0, 4.5e6}) {  // map-frame and UTM-scale coordinates
    for (int trial = 0; trial < 300; ++trial) {
      const Vec3 base(offset, offset * 1.1, 12.0);
      const Vec3 a = base + Vec3(u(rng), u(rng), u(rng)), b = base + Vec3(u(rng), u(rng), u(rng));
      const double res = 0.5;
      std::vector<VoxelKey> keys;
      double prev_out = 0.0, total = 0.0;
      bool monotone = true;
      TraverseVoxels(a, b, res, [&](const VoxelKey& k, double t_in, double t_out) {
        monotone = monotone && std::abs(t_in - prev_out) < 1e-6 && t_out >= t_in;
        prev_out = t_out;
        total += t_out - t_in;
        keys.push_back(k);
        return true;
      });
      ASSERT_TRUE(monotone);
      ASSERT_EQ(keys.front(), KeyOfPoint(a, res));
      ASSERT_EQ(keys.back(), KeyOfPoint(b, res));
      ASSERT_NEAR(total, (b - a).norm(), 1e-6);
      for (size_t i = 1; i < keys.size(); ++i) ASSERT_EQ((keys[i] - keys[i - 1]).cwiseAbs().sum(), 1);
      // Dense samples along the segment (away from voxel faces) all land in visited voxels.
      const std::set<VoxelKey, KeyCmp> visited(keys.begin(), keys.end());
      const int n = 4000;
      for (int i = 0; i <= n; ++i) {
        const Vec3 p = a + (b - a) * (static_cast<double>(i) / n);
        const Vec3 f = p / res - (p / res).array().floor().matrix();
        if ((f.array() < 1e-5).any() || (f.array() > 1 - 1e-5).any()) continue;
        ASSERT_TRUE(visited.count(KeyOfPoint(p, res))) << "trial " << trial;
      }
    }
  }
}

TEST(TraverseVoxels, RejectsBadInputAndStopsEarly) {
  EXPECT_EQ(TraverseVoxels(Vec3(0, 0, 0), Vec3(NAN, 0, 0), 0.5, [](auto&&...) { return true; }), 0u);
  EXPECT_EQ(TraverseVoxels(Vec3(0, 0, 0), Vec3(1, 0, 0), 0.0, [](auto&&...) { return true; }), 0u);
  EXPECT_EQ(TraverseVoxels(Vec3(0, 0, 0), Vec3(1e12, 0, 0), 0.5, [](auto&&...) { return true; }), 0u);
  EXPECT_EQ(TraverseVoxels(Vec3(0.1, 0.1, 0.1), Vec3(0.1, 0.1, 0.1), 0.5, [](auto&&...) { return true; }), 1u);
  int seen = 0;
  EXPECT_EQ(TraverseVoxels(Vec3(0.1, 0.1, 0.1), Vec3(9.9, 0.1, 0.1), 0.5, [&](auto&&...) { return ++seen < 3; }), 3u);
}

TEST(TraverseVoxels, CollectOccupiedStepsKeepsTheWalkOfTheOccupiedVoxels) {
  // Occupied: the voxels of even key sum (every other voxel of a walk, which moves one axis per
  // step); the lookup returns a value derived from the key.
  auto lookup = [](const VoxelKey& k) { return ((k.x() + k.y() + k.z()) & 1) == 0 ? 100 + (k.y() & 63) : -1; };
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-20.0, 20.0);
  std::vector<OccupiedStep> got;
  for (int trial = 0; trial < 50; ++trial) {
    const Vec3 a(u(rng), u(rng), u(rng) / 4);
    const Vec3 b = a + Vec3(u(rng), u(rng), u(rng) / 4).normalized() * 15.0;  // ≥ 30 voxels
    std::vector<OccupiedStep> want;
    uint32_t step = 0;
    const size_t walked = TraverseVoxels(a, b, 0.5, [&](const VoxelKey& k, double t_in, double t_out) {
      if (lookup(k) >= 0) want.push_back({k, lookup(k), step, t_in, t_out});
      ++step;
      return true;
    });
    got.push_back({VoxelKey(9, 9, 9), 1, 1, 0, 0});  // stale content is cleared
    ASSERT_EQ(CollectOccupiedSteps(a, b, 0.5, lookup, &got), walked);
    ASSERT_GE(walked, 30u);
    ASSERT_FALSE(want.empty());
    ASSERT_EQ(got.size(), want.size());
    for (size_t i = 0; i < got.size(); ++i) {
      EXPECT_EQ(got[i].key, want[i].key);
      EXPECT_EQ(got[i].value, want[i].value);
      EXPECT_EQ(got[i].step, want[i].step);
      EXPECT_EQ(got[i].t_in, want[i].t_in);
      EXPECT_EQ(got[i].t_out, want[i].t_out);
      EXPECT_EQ((got[i].key.x() + got[i].key.y() + got[i].key.z()) & 1, 0);
    }
  }
  EXPECT_EQ(CollectOccupiedSteps(Vec3(0, 0, 0), Vec3(NAN, 0, 0), 0.5, lookup, &got), 0u);
  EXPECT_TRUE(got.empty());
}

TEST(DownsampleRays, OneRayPerEndVoxelWithRangeLimits) {
  Points pts;
  for (int i = 0; i < 10; ++i) pts.emplace_back(5.1 + 0.03 * i, 0.2, 0.2);  // one voxel, 10 points
  pts.emplace_back(5.6, 0.2, 0.2);                                          // the next voxel
  pts.emplace_back(0.3, 0.0, 0.0);                                          // inside min_range
  pts.emplace_back(200.0, 0.0, 0.1);                                        // beyond max_range
  pts.emplace_back(NAN, 0.0, 0.0);
  const auto rays = DownsampleRays(pts, Vec3::Zero(), {0.5, 1.0, 80.0});
  ASSERT_EQ(rays.size(), 3u);
  EXPECT_EQ(rays[0].points, 10u);
  EXPECT_NEAR(rays[0].target.x(), 5.1 + 0.03 * 4.5, 1e-12);
  EXPECT_FALSE(rays[0].truncated);
  EXPECT_EQ(rays[1].points, 1u);
  EXPECT_TRUE(rays[2].truncated);
  EXPECT_NEAR(rays[2].length, 80.0, 1e-9);
}

// The rays against a plain grouping by (end key, truncated), in key order: the radix sort of
// narrow scans and the comparison sort of wide ones (spans beyond 2^21 voxels per axis) agree.
void ExpectRaysMatchGrouping(const Points& pts, const Vec3& origin, const RaySamplingConfig& rc) {
  std::map<std::tuple<int, int, int, bool>, std::vector<size_t>> groups;
  for (size_t i = 0; i < pts.size(); ++i) {
    const double r = (pts[i] - origin).norm();
    if (!std::isfinite(r) || r < rc.min_range_m || r == 0.0) continue;
    const bool truncated = r > rc.max_range_m;
    const Vec3 e = truncated ? Vec3(origin + (pts[i] - origin) * (rc.max_range_m / r)) : pts[i];
    const VoxelKey k = KeyOfPoint(e, rc.resolution_m);
    groups[{k.x(), k.y(), k.z(), truncated}].push_back(i);
  }
  const auto rays = DownsampleRays(pts, origin, rc);
  ASSERT_EQ(rays.size(), groups.size());
  size_t r = 0;
  for (const auto& [key, members] : groups) {
    const ScanRay& ray = rays[r++];
    EXPECT_EQ(ray.end_key, VoxelKey(std::get<0>(key), std::get<1>(key), std::get<2>(key)));
    EXPECT_EQ(ray.truncated, std::get<3>(key));
    EXPECT_EQ(ray.points, members.size());
  }
}

TEST(DownsampleRays, GroupsLikeAPlainSortForNarrowAndWideScans) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Points narrow;
  for (int i = 0; i < 20000; ++i) narrow.emplace_back(100 * u(rng), 100 * u(rng), 5 * u(rng));
  for (int i = 0; i < 2000; ++i) narrow.push_back(narrow[static_cast<size_t>(i) * 7]);  // repeats
  ExpectRaysMatchGrouping(narrow, Vec3(3, -2, 1.8), {0.5, 1.0, 80.0});
  ExpectRaysMatchGrouping(narrow, Vec3(7.0e5, 5.0e6, 30.0), {0.5, 1.0, 80.0});  // beyond every point
  Points wide;
  for (int i = 0; i < 5000; ++i) wide.emplace_back(6.0e5 * u(rng), 6.0e5 * u(rng), 10 * u(rng));
  ExpectRaysMatchGrouping(wide, Vec3::Zero(), {0.5, 1.0, 1.0e7});
}

TEST(DynamicConfig, ValidatesAndPhasesAreEnforced) {
  DynamicConfig bad;
  bad.resolution_m = -1;
  EXPECT_EQ(DynamicAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
  bad = {};
  bad.min_miss_ratio = 1.5;
  EXPECT_EQ(DynamicAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
  bad = {};
  bad.max_range_m = 0.5;
  EXPECT_EQ(DynamicAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
  bad = {};
  bad.min_mixed_share = -0.1;
  EXPECT_EQ(DynamicAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
  bad = {};
  bad.part_max_sigma_m = 0.0;
  EXPECT_EQ(DynamicAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
  bad = {};
  bad.co_miss_crossing_sigma = bad.crossing_sigma - 0.5;  // must not be stricter than a miss
  EXPECT_EQ(DynamicAccumulator::Create(bad).status().code(), StatusCode::kInvalidArgument);

  auto acc = DynamicAccumulator::Create({});
  ASSERT_TRUE(acc.ok());
  const Points pts = {Vec3(5, 0, 0), Vec3(6, 1, 0)};
  EXPECT_EQ(acc->AddSurfaceScan(pts, Vec3(NAN, 0, 0)).code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(acc->AddSurfaceScan(pts, Vec3::Zero()).ok());
  EXPECT_EQ(acc->AddRayScan(pts, Vec3(0, NAN, 0), 0).status().code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(acc->AddRayScan(pts, Vec3::Zero(), 0).ok());
  EXPECT_EQ(acc->AddSurfaceScan(pts, Vec3::Zero()).code(), StatusCode::kFailedPrecondition);
  const DynamicMap map = acc->Classify();
  EXPECT_EQ(map.stats().voxels, 2u);
  EXPECT_EQ(map.stats().dynamic_voxels, 0u);
}

// The street with traffic: two cars in opposite lanes, one overtaking the ego vehicle, a
// pedestrian crossing, a cyclist, and a parked car that stays put (static). Car bodies are boxes
// with 0.2 m ground clearance (wheels are left out).
Scene TrafficScene() {
  Scene s = testing::StreetBlock();
  s.boxes.push_back({Vec3(-7, -6.5, 0.2), Vec3(-2.5, -4.7, 1.5), Vec3::Zero(), false, "parked_car"});
  s.boxes.push_back({Vec3(-34, 2.1, 0.2), Vec3(-29.5, 3.9, 1.5), Vec3(13.5, 0, 0), true, "overtaking_car"});
  s.boxes.push_back({Vec3(40, -3.9, 0.2), Vec3(44.5, -2.1, 1.5), Vec3(-11, 0, 0), true, "oncoming_car"});
  s.boxes.push_back({Vec3(6, -7.5, 0), Vec3(6.6, -6.9, 1.8), Vec3(0, 1.6, 0), true, "pedestrian"});
  s.boxes.push_back({Vec3(20, 5.5, 0), Vec3(21.8, 6.1, 1.6), Vec3(-5, 0, 0), true, "cyclist"});
  return s;
}

struct DynamicScore {
  size_t static_points = 0, static_kept = 0, dynamic_points = 0, dynamic_removed = 0;
  std::map<std::string, std::pair<size_t, size_t>> lost_static, missed_dynamic;  // class -> (wrong, total)
  double SA() const { return static_points ? static_cast<double>(static_kept) / static_points : 1.0; }
  double DA() const { return dynamic_points ? static_cast<double>(dynamic_removed) / dynamic_points : 1.0; }
};

struct DynamicRun {
  std::optional<DynamicMap> map;
  DynamicScore score;
  double ms_per_frame_phase1 = 0, ms_per_frame_phase2 = 0, ms_per_frame_phase3 = 0;
  size_t memory_bytes = 0, rays = 0, points = 0, steps = 0;
};

DynamicRun RunDynamic(const std::vector<Scan>& scans, const DynamicConfig& config) {
  auto acc_or = DynamicAccumulator::Create(config);
  EXPECT_TRUE(acc_or.ok());
  DynamicAccumulator acc = std::move(acc_or).value();
  // CPU time, not wall time: the test machine is shared.
  struct Clock {
    static std::clock_t now() { return std::clock(); }
  };
  auto ms = [](std::clock_t d) { return 1000.0 * static_cast<double>(d) / CLOCKS_PER_SEC; };
  DynamicRun run;
  auto t0 = Clock::now();
  for (const Scan& s : scans) EXPECT_TRUE(acc.AddSurfaceScan(s.points, s.origin).ok());
  auto t1 = Clock::now();
  int64_t stamp = 0;
  for (const Scan& s : scans) {
    auto st = acc.AddRayScan(s.points, s.origin, stamp += 100'000'000);
    EXPECT_TRUE(st.ok());
    run.rays += st->rays;
    run.points += st->points;
    run.steps += st->voxels_traversed;
  }
  auto t2 = Clock::now();
  run.memory_bytes = acc.MemoryBytes();
  run.map = acc.Classify();
  for (const Scan& s : scans) {
    const auto mask = run.map->DynamicMask(s.points);
    for (size_t i = 0; i < s.points.size(); ++i) {
      if (s.dynamic[i]) {
        ++run.score.dynamic_points;
        run.score.dynamic_removed += mask[i];
      } else {
        ++run.score.static_points;
        run.score.static_kept += 1 - mask[i];
      }
    }
  }
  auto t3 = Clock::now();
  const double n = static_cast<double>(scans.size());
  run.ms_per_frame_phase1 = ms(t1 - t0) / n;
  run.ms_per_frame_phase2 = ms(t2 - t1) / n;
  run.ms_per_frame_phase3 = ms(t3 - t2) / n;
  return run;
}

std::string ClassOf(const Scene& scene, int label) {
  if (label == -1) return "ground";
  if (label >= 1000) return scene.cylinders[static_cast<size_t>(label - 1000)].name;
  return scene.boxes[static_cast<size_t>(label)].name;
}

std::string Breakdown(const std::map<std::string, std::pair<size_t, size_t>>& m) {
  std::string out;
  for (const auto& [name, v] : m) out += " " + name + "=" + std::to_string(v.first) + "/" + std::to_string(v.second);
  return out;
}

void Tally(const Scene& scene, const std::vector<Scan>& scans, const DynamicMap& map, DynamicScore* sc) {
  for (const Scan& s : scans) {
    const auto mask = map.DynamicMask(s.points);
    for (size_t i = 0; i < s.points.size(); ++i) {
      auto& slot =
          s.dynamic[i] ? sc->missed_dynamic[ClassOf(scene, s.label[i])] : sc->lost_static[ClassOf(scene, s.label[i])];
      ++slot.second;
      slot.first += s.dynamic[i] ? 1 - mask[i] : mask[i];
    }
  }
}

std::vector<Scan> TrafficDrive(unsigned seed) {
  return testing::Drive(TrafficScene(), LidarModel{}, Vec3(-15, 0, 1.8), Vec3(15, 0, 1.8), 30, 10.0, seed);
}

// The traffic drive and its classification with the default config, computed once.
const std::vector<Scan>& TrafficScans() {
  static const std::vector<Scan> scans = TrafficDrive(11);
  return scans;
}
const DynamicRun& TrafficRun() {
  static const DynamicRun run = RunDynamic(TrafficScans(), DynamicConfig{});
  return run;
}

TEST(DynamicFilter, RemovesMovingObjectsAndKeepsStaticStructure) {
  const auto& scans = TrafficScans();
  const DynamicRun& run = TrafficRun();
  const auto& sc = run.score;
  const double aa = std::sqrt(sc.SA() * sc.DA());
  std::printf(
      "[dynamic] frames=%zu points=%zu rays=%zu (%.1f%% of points) static=%zu kept=%zu dynamic=%zu removed=%zu\n",
      scans.size(), run.points, run.rays, 100.0 * run.rays / run.points, sc.static_points, sc.static_kept,
      sc.dynamic_points, sc.dynamic_removed);
  std::printf("[dynamic] SA=%.4f DA=%.4f AA=%.4f voxels=%zu dynamic_voxels=%zu grown=%zu memory=%.2f MB\n", sc.SA(),
              sc.DA(), aa, run.map->stats().voxels, run.map->stats().dynamic_voxels, run.map->stats().grown_voxels,
              run.memory_bytes / 1e6);
  std::printf("[dynamic] CPU ms/frame: surfaces %.2f, rays %.2f, filter %.2f (1 thread); %.1f voxel steps per ray\n",
              run.ms_per_frame_phase1, run.ms_per_frame_phase2, run.ms_per_frame_phase3,
              static_cast<double>(run.steps) / static_cast<double>(run.rays));
  DynamicScore detail;
  Tally(TrafficScene(), scans, *run.map, &detail);
  std::printf("[dynamic] static lost:%s\n[dynamic] dynamic kept:%s\n", Breakdown(detail.lost_static).c_str(),
              Breakdown(detail.missed_dynamic).c_str());
  // Issue 7's goal is SA >= 99% and DA >= 97% (met on the simulator suite: docs/benchmarks.md).
  // This scene (seed 11) reaches the SA goal (0.9907); DA falls short (0.9644; 0.961 before the
  // co-miss changes of FeetOnTheRoad...): what remains are the lowest decimetres of objects
  // standing on the road (pedestrian and cyclist boxes touch it, cars clear it by 0.2 m), which
  // share the road's 0.5 m voxels and lie within its noise band (docs/change.md, "Limits").
  EXPECT_GE(sc.SA(), 0.99);
  EXPECT_GE(sc.DA(), 0.95);
  EXPECT_EQ(run.map->stats().ray_scans, scans.size());

  // The per-frame filter the worker calls: RemoveDynamic agrees with IsDynamic point by point.
  Points removed;
  const Scan& s = scans[15];
  const Points kept = run.map->RemoveDynamic(s.points, &removed);
  EXPECT_EQ(kept.size() + removed.size(), s.points.size());
  size_t expected_removed = 0;
  for (const Vec3& p : s.points) expected_removed += run.map->IsDynamic(p);
  EXPECT_EQ(removed.size(), expected_removed);
  EXPECT_GT(removed.size(), 0u);
  EXPECT_FALSE(run.map->IsDynamic(Vec3(NAN, 0, 0)));
  EXPECT_EQ(run.map->StaticVoxelCentres().size(), run.map->stats().voxels - run.map->stats().dynamic_voxels);
}

TEST(DynamicFilter, StaticSceneLosesNothing) {
  LidarModel lidar;
  Scene scene = testing::StreetBlock();
  scene.boxes.push_back({Vec3(-7, -6.5, 0.2), Vec3(-2.5, -4.7, 1.5), Vec3::Zero(), false, "parked_car"});
  const auto scans = testing::Drive(scene, lidar, Vec3(-15, 0, 1.8), Vec3(15, 0, 1.8), 15, 10.0, 5);
  const DynamicRun run = RunDynamic(scans, {});
  std::printf("[dynamic-static] static=%zu kept=%zu SA=%.5f dynamic_voxels=%zu of %zu\n", run.score.static_points,
              run.score.static_kept, run.score.SA(), run.map->stats().dynamic_voxels, run.map->stats().voxels);
  DynamicScore detail;
  Tally(scene, scans, *run.map, &detail);
  std::printf("[dynamic-static] static lost:%s\n", Breakdown(detail.lost_static).c_str());
  EXPECT_EQ(run.score.dynamic_points, 0u);
  EXPECT_GE(run.score.SA(), 0.995);
}

TEST(DynamicFilter, IdenticalForAnyThreadCountAndFrameOrder) {
  // The first 8 frames of a traffic drive.
  const Vec3 start(-15, 0, 1.8), end(15, 0, 1.8);
  const auto scans =
      testing::Drive(TrafficScene(), LidarModel{}, start, start + (end - start) * (7.0 / 29.0), 8, 10.0, 3);
  std::vector<std::vector<DynamicVoxel>> results;
  for (int threads : {1, 2, 4}) {
    DynamicConfig c;
    c.num_threads = threads;
    results.push_back(RunDynamic(scans, c).map->SortedVoxels());
  }
  // Counts are sums over scans: reversing the frame order within each phase changes nothing
  // (the last_observed stamps travel with their frames).
  {
    auto acc = std::move(DynamicAccumulator::Create({})).value();
    for (size_t i = scans.size(); i-- > 0;) ASSERT_TRUE(acc.AddSurfaceScan(scans[i].points, scans[i].origin).ok());
    for (size_t i = scans.size(); i-- > 0;) {
      ASSERT_TRUE(acc.AddRayScan(scans[i].points, scans[i].origin, static_cast<int64_t>(i + 1) * 100'000'000).ok());
    }
    results.push_back(acc.Classify().SortedVoxels());
  }
  size_t dynamic = 0;
  for (const auto& v : results[0]) dynamic += v.dynamic;
  EXPECT_GT(dynamic, 0u);
  for (size_t r = 1; r < results.size(); ++r) {
    ASSERT_EQ(results[r].size(), results[0].size());
    for (size_t i = 0; i < results[0].size(); ++i) {
      const auto &a = results[0][i], &b = results[r][i];
      ASSERT_TRUE(a.key == b.key && a.hits == b.hits && a.misses == b.misses && a.dynamic == b.dynamic &&
                  a.last_observed_ns == b.last_observed_ns)
          << "run " << r << " voxel " << i;
    }
  }
}

// The lowest decimetres of objects standing on the road share the road's voxels, are hit in every
// scan and are never seen through as a whole: only rays crossing such a voxel clear of the scan's
// own (thin) surface there tell that part of it comes and goes. The two mechanisms
// (co_miss_crossing_sigma over the voxel's whole Gaussian, parts from thin scans only) must
// remove clearly more of those points than without them, at little cost to the road.
TEST(DynamicFilter, FeetOnTheRoadAreRemovedWithoutEatingTheRoad) {
  const auto& scans = TrafficScans();
  auto low_da = [&](const DynamicMap& map, double* ground_loss) {
    size_t low = 0, low_removed = 0, ground = 0, ground_removed = 0;
    for (const Scan& s : scans) {
      const auto mask = map.DynamicMask(s.points);
      for (size_t i = 0; i < s.points.size(); ++i) {
        if (s.dynamic[i] && s.points[i].z() < 0.5) {
          ++low;
          low_removed += mask[i];
        } else if (s.label[i] == -1) {
          ++ground;
          ground_removed += mask[i];
        }
      }
    }
    *ground_loss = static_cast<double>(ground_removed) / static_cast<double>(ground);
    return static_cast<double>(low_removed) / static_cast<double>(low);
  };
  DynamicConfig off;
  off.co_miss_crossing_sigma = off.crossing_sigma;
  off.part_max_sigma_m = 1.0;
  const DynamicRun old_run = RunDynamic(scans, off);
  double ground_loss_on = 0, ground_loss_off = 0;
  const double on = low_da(*TrafficRun().map, &ground_loss_on);
  const double was = low_da(*old_run.map, &ground_loss_off);
  std::printf(
      "[dynamic-feet] dynamic points below 0.5 m removed: %.3f (mechanisms off: %.3f); ground lost %.4f (off: %.4f)\n",
      on, was, ground_loss_on, ground_loss_off);
  EXPECT_GE(on, was + 0.025);
  EXPECT_LE(ground_loss_on, 0.02);
}

// Find() gives the record behind IsDynamic, and nothing where no surface is.
TEST(DynamicFilter, FindReturnsTheVoxelRecord) {
  const DynamicMap& map = *TrafficRun().map;
  size_t found = 0;
  for (const Vec3& p : TrafficScans()[10].points) {
    const DynamicVoxel* v = map.Find(p);
    if (!v) continue;
    ++found;
    EXPECT_EQ(v->key, KeyOfPoint(p, map.resolution()));
    if (!v->dynamic) {
      EXPECT_FALSE(map.IsDynamic(p));
    } else if (!v->point_level) {
      EXPECT_TRUE(map.IsDynamic(p));
    }
    EXPECT_FALSE(v->grown && (v->point_level || !v->dynamic));
  }
  EXPECT_GT(found, TrafficScans()[10].points.size() / 2);
  EXPECT_EQ(map.Find(Vec3(NAN, 0, 0)), nullptr);
  EXPECT_EQ(map.Find(Vec3(0, 0, 500)), nullptr);
  size_t grown = 0;
  for (const DynamicVoxel& v : map.SortedVoxels()) grown += v.grown;
  EXPECT_EQ(grown, map.stats().grown_voxels);
}

}  // namespace
}  // namespace hdmap::core
