// Simulator scenarios end to end: determinism of the written bytes, a valid drive log, motion
// during the sweep consistent with the time offsets, change truth consistent with both worlds and
// with what the drives see, and dynamic labels on the actors.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <tuple>

#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "hdmap/tools/sim/output.hpp"
#include "hdmap/tools/sim/simulator.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools::sim {
namespace {

namespace fs = std::filesystem;
using VoxelKey = std::tuple<int, int, int>;

// Small and fast: 16 beams, 1 deg columns, a short street.
SimConfig SmallConfig(const std::string& scenario, double length = 120.0) {
  SimConfig c;
  c.scenario = ParseScenario(scenario).value();
  c.seed = 3;
  c.route.length_m = length;
  c.route.margin_m = 40;
  c.lidar.beams = 16;
  c.lidar.azimuth_resolution_deg = 1.0;
  c.lidar.max_range_m = 80;
  return c;
}

SimConfig NoiseFree(SimConfig c) {
  c.lidar.range_noise_sigma_m = 0;
  c.lidar.foliage_extra_sigma_m = 0;
  c.lidar.dropout_probability = 0;
  c.lidar.intensity_noise_sigma = 0;
  return c;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// Points of a frame in the world frame (each at its own capture time), with labels and object ids.
struct WorldPoint {
  Vec3 p;
  Vec3 origin;
  double t;
  uint8_t label;
  uint32_t object;
  float range;
};
std::vector<WorldPoint> WorldPoints(const Simulator& sim, const v1::DriveLogFrame& f, const FrameTruth& truth) {
  auto scan = storage::UnpackLidarScan(f.points());
  EXPECT_TRUE(scan.ok());
  std::vector<WorldPoint> out;
  core::Pose T = core::Pose::Identity();
  double last_t = -1.0;
  for (size_t i = 0; i < scan->size(); ++i) {
    const double t = (f.timestamp_ns() - sim.config().start_time_ns) * 1e-9 + scan->time_offset[i];
    if (t != last_t) T = sim.SensorPose(t), last_t = t;  // points of one column share their time
    const Vec3 ps = scan->xyz[i].cast<double>();
    out.push_back({T * ps, T.translation(), t, scan->label[i], truth.point_object[i], static_cast<float>(ps.norm())});
  }
  return out;
}

VoxelKey Voxel(const Vec3& p, double res) {
  return {static_cast<int>(std::floor(p.x() / res)), static_cast<int>(std::floor(p.y() / res)),
          static_cast<int>(std::floor(p.z() / res))};
}

Status Ignore(const v1::DriveLogHeader&) { return Status::Ok(); }

TEST(SimConfig, ScenariosParseAndBadValuesAreRejected) {
  EXPECT_FALSE(ParseScenario("base")->changed);
  EXPECT_TRUE(ParseScenario("changed")->changed);
  EXPECT_TRUE(ParseScenario("dynamic")->dynamic);
  EXPECT_TRUE(ParseScenario("changed+dynamic")->changed && ParseScenario("dynamic+changed")->dynamic);
  EXPECT_EQ(ParseScenario("chaos").status().code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(ValidateConfig(SimConfig{}).ok());
  auto rejects = [](auto&& edit, const std::string& field) {
    SimConfig c;
    edit(c);
    const Status s = ValidateConfig(c);
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << field;
    EXPECT_NE(s.message().find(field), std::string::npos) << s.message();
    EXPECT_FALSE(Simulator::Create(c).ok());
  };
  rejects([](SimConfig& c) { c.lidar.beams = 0; }, "beams");
  rejects([](SimConfig& c) { c.lidar.dropout_probability = 1.0; }, "dropout");
  rejects([](SimConfig& c) { c.gnss.horizontal_sigma_m = -1; }, "gnss");
  rejects([](SimConfig& c) { c.route.length_m = NAN; }, "length_m");
  rejects([](SimConfig& c) { c.drive.speed_variation_mps = 20; }, "speed_variation");
  rejects([](SimConfig& c) { c.lidar.vfov_min_deg = 10, c.lidar.vfov_max_deg = -10; }, "field of view");
  rejects([](SimConfig& c) { c.origin.latitude_deg = 95; }, "latitude");
  rejects([](SimConfig& c) { c.evidence_resolution_m = 0; }, "evidence_resolution");
}

TEST(Simulator, SameSeedGivesTheSameBytesOnAnyThreadCount) {
  testing::TempDir a, b, c;
  SimConfig cfg = SmallConfig("changed+dynamic");
  cfg.lidar.azimuth_resolution_deg = 2.0;
  cfg.actors.actors_per_km = 60;
  cfg.threads = 1;
  auto s1 = Simulator::Create(cfg);
  ASSERT_TRUE(s1.ok()) << s1.status().ToString();
  OutputOptions oo;
  oo.sync = false;
  OutputFiles f1, f2, f3;
  auto r1 = RunToDirectory(**s1, a.path(), oo, &f1);
  ASSERT_TRUE(r1.ok()) << r1.status().ToString();
  cfg.threads = 2;
  auto s2 = Simulator::Create(cfg);
  ASSERT_TRUE(s2.ok());
  auto r2 = RunToDirectory(**s2, b.path(), oo, &f2);
  ASSERT_TRUE(r2.ok()) << r2.status().ToString();
  EXPECT_GT(r1->frames, 80u);
  EXPECT_GT(r1->dynamic_points, 0u);
  EXPECT_GT(r1->mask.voxels.size(), 0u);
  for (const char* name : {"log.hdlog", "trajectory_vehicle.tum", "trajectory_sensor.tum", "frames.csv", "world.json",
                           "map_projector_info.yaml", "changes.json", "change_mask.csv", "actors.csv"}) {
    const std::string x = ReadFile(a.path() + "/" + name), y = ReadFile(b.path() + "/" + name);
    EXPECT_FALSE(x.empty()) << name;
    EXPECT_TRUE(x == y) << name << " differs between 1 and 2 threads";
  }
  // Another drive of the same world: same world and change truth, different noise and actors.
  cfg.drive_seed = 99;
  auto s3 = Simulator::Create(cfg);
  ASSERT_TRUE(s3.ok());
  ASSERT_TRUE(RunToDirectory(**s3, c.path(), oo, &f3).ok());
  EXPECT_NE(ReadFile(a.path() + "/log.hdlog"), ReadFile(c.path() + "/log.hdlog"));
  EXPECT_EQ(ReadFile(a.path() + "/trajectory_vehicle.tum"), ReadFile(c.path() + "/trajectory_vehicle.tum"));
  EXPECT_EQ((*s1)->changes().size(), (*s3)->changes().size());
  EXPECT_EQ((*s1)->change_mask().voxels.size(), (*s3)->change_mask().voxels.size());
  // Without --overwrite an existing log is not replaced.
  EXPECT_EQ(RunToDirectory(**s1, a.path(), oo, nullptr).status().code(), StatusCode::kAlreadyExists);
}

// A keyframe log is the full-rate log's subset: every written frame is the full-rate frame of the
// same sweep (same timestamp, points, GNSS/INS and odometry noise), re-indexed 0, 1, ..., and
// consecutive frames are at least every_m apart (and at most one sweep's travel more).
TEST(Simulator, KeyframeLogsAreTheFullRateFramesEveryFewMetres) {
  SimConfig cfg = SmallConfig("changed+dynamic");
  cfg.lidar.azimuth_resolution_deg = 2.0;
  std::map<int64_t, std::string> full;  // by timestamp, the frame without its index
  std::map<int64_t, Vec3> where;
  {
    auto sim = Simulator::Create(cfg);
    ASSERT_TRUE(sim.ok()) << sim.status().ToString();
    auto r = (*sim)->Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth& t) {
      v1::DriveLogFrame g = f;
      g.clear_index();
      full[f.timestamp_ns()] = g.SerializeAsString();
      where[f.timestamp_ns()] = t.T_world_vehicle.translation();
      return Status::Ok();
    });
    ASSERT_TRUE(r.ok()) << r.status().ToString();
  }
  cfg.keyframes.every_m = 3.0;
  auto sim = Simulator::Create(cfg);
  ASSERT_TRUE(sim.ok());
  std::vector<int64_t> stamps;
  uint64_t next_index = 0;
  auto r = (*sim)->Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth& t) {
    EXPECT_EQ(f.index(), next_index++);
    EXPECT_EQ(t.index, f.index());
    v1::DriveLogFrame g = f;
    g.clear_index();
    auto it = full.find(f.timestamp_ns());
    EXPECT_NE(it, full.end()) << "a keyframe at a time the full-rate log has no frame";
    if (it != full.end()) {
      EXPECT_TRUE(it->second == g.SerializeAsString()) << "keyframe " << f.index();
    }
    stamps.push_back(f.timestamp_ns());
    return Status::Ok();
  });
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_GT(stamps.size(), 5u);
  EXPECT_LT(stamps.size() * 2, full.size());  // ~1 m per sweep: a third of the sweeps
  EXPECT_EQ(stamps.front(), full.begin()->first);
  for (size_t i = 1; i < stamps.size(); ++i) {
    const double d = (where[stamps[i]] - where[stamps[i - 1]]).norm();
    EXPECT_GE(d, 3.0) << i;
    EXPECT_LT(d, 3.0 + 2.5) << i;  // at most one sweep's travel beyond the threshold
  }
  cfg.keyframes.every_m = -1;
  EXPECT_FALSE(ValidateConfig(cfg).ok());
}

TEST(Simulator, WritesAValidLogWithTimeOffsetsAndLabels) {
  testing::TempDir dir;
  SimConfig cfg = SmallConfig("dynamic");
  cfg.log_true_poses = true;
  auto sim = Simulator::Create(cfg);
  ASSERT_TRUE(sim.ok());
  OutputOptions oo;
  oo.sync = false;
  OutputFiles files;
  auto res = RunToDirectory(**sim, dir.path(), oo, &files);
  ASSERT_TRUE(res.ok()) << res.status().ToString();
  auto reader = storage::LogReader::Open(files.log);
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  storage::DriveLogValidator validator;
  auto header = (*reader)->ReadHeader();
  ASSERT_TRUE(header.ok());
  ASSERT_TRUE(validator.CheckHeader(*header).ok()) << validator.CheckHeader(*header).ToString();
  EXPECT_EQ(header->sensors(0).beams(), 16u);
  EXPECT_EQ(header->local_frame(), "sim_world");
  const double period = 0.1;
  v1::DriveLogFrame f;
  int64_t last_ts = 0;
  uint64_t frames = 0, points = 0;
  std::ifstream tum(files.trajectory_vehicle);
  std::string line;
  std::getline(tum, line);  // comment
  for (;;) {
    auto more = (*reader)->Next(&f);
    ASSERT_TRUE(more.ok()) << more.status().ToString();
    if (!*more) break;
    const Status v = validator.CheckFrame(f);
    ASSERT_TRUE(v.ok()) << v.ToString();
    auto scan = storage::UnpackLidarScan(f.points());
    ASSERT_TRUE(scan.ok());
    ASSERT_EQ(scan->time_offset.size(), scan->size());
    ASSERT_EQ(scan->label.size(), scan->size());
    EXPECT_EQ(scan->time_offset.front(), 0.0f);  // the timestamp is the first point's time
    for (size_t i = 1; i < scan->size(); ++i) ASSERT_GE(scan->time_offset[i], scan->time_offset[i - 1]);
    EXPECT_LT(scan->time_offset.back(), period);
    for (uint8_t l : scan->label) ASSERT_TRUE(l == 1 || l == 2);
    if (frames > 0) {
      EXPECT_NEAR((f.timestamp_ns() - last_ts) * 1e-9, period, 1e-3);
    }
    last_ts = f.timestamp_ns();
    // The pose in the frame is the one in the TUM truth file.
    std::getline(tum, line);
    std::istringstream ls(line);
    double ts, x, y, z;
    ls >> ts >> x >> y >> z;
    EXPECT_NEAR(ts, f.timestamp_ns() * 1e-9, 1e-6);
    EXPECT_NEAR(f.t_local_vehicle().m(3), x, 1e-5);
    EXPECT_NEAR(f.t_local_vehicle().m(7), y, 1e-5);
    ++frames;
    points += scan->size();
  }
  EXPECT_EQ(frames, res->frames);
  EXPECT_EQ(points, res->points);
  // The projector file carries the origin.
  const std::string yaml = ReadFile(files.projector_yaml);
  EXPECT_NE(yaml.find("projector_type: LocalCartesian"), std::string::npos);
  EXPECT_NE(yaml.find("latitude: 48.137154"), std::string::npos);
  double lat, lon, h;
  (*sim)->ToGeodetic(Vec3::Zero(), &lat, &lon, &h);
  EXPECT_NEAR(lat, cfg.origin.latitude_deg, 1e-12);
  EXPECT_NEAR(h, cfg.origin.height_m, 1e-6);
}

// Each point, placed with the sensor pose at its own time, lies on the world's surface; placed
// with the frame-start pose (no deskew) it is off by up to the distance driven in the sweep.
TEST(Simulator, MotionDuringTheSweepMatchesTheTimeOffsets) {
  SimConfig cfg = NoiseFree(SmallConfig("base"));
  cfg.max_frames = 12;
  auto sim = Simulator::Create(cfg);
  ASSERT_TRUE(sim.ok());
  size_t checked = 0, skewed = 0;
  double max_err = 0;
  auto r = (*sim)->Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth& truth) {
    if (truth.index % 4 != 3) return Status::Ok();
    const core::Pose T0 = (*sim)->SensorPose(truth.time_s);
    EXPECT_NEAR((T0.translation() - truth.T_world_sensor.translation()).norm(), 0.0, 1e-9);
    auto scan = storage::UnpackLidarScan(f.points());
    const auto pts = WorldPoints(**sim, f, truth);
    for (size_t i = 0; i < pts.size(); i += 7) {
      const WorldPoint& w = pts[i];
      const Vec3 d = (w.p - w.origin).normalized();
      Hit hit;
      EXPECT_TRUE((*sim)->world().Cast(w.origin, d, 200.0, &hit));
      const double err = std::abs(hit.range - w.range);
      max_err = std::max(max_err, err);
      EXPECT_LT(err, 2e-3) << "point " << i << " t " << w.t;
      // Without deskewing: the same sensor-frame point from the frame-start pose.
      const Vec3 p0 = T0 * scan->xyz[i].cast<double>();
      if ((p0 - w.p).norm() > 0.2) ++skewed;
      ++checked;
    }
    return Status::Ok();
  });
  ASSERT_TRUE(r.ok());
  EXPECT_GT(checked, 2000u);
  EXPECT_GT(skewed, checked / 2);  // ~10 m/s x 0.1 s: most points move by more than 0.2 m
}

// The truth trajectory files hold one pose per frame; docs/formats.md promises that interpolating
// them (linear position, slerp rotation) gives any point's sensor pose within 2 mm and 0.015 deg.
TEST(Simulator, InterpolatedTruthPosesMatchThePoseAtEveryPointTime) {
  SimConfig cfg = SmallConfig("base", 1000.0);
  cfg.lidar.beams = 1;
  cfg.lidar.vfov_min_deg = cfg.lidar.vfov_max_deg = -10;
  cfg.lidar.azimuth_resolution_deg = 10;
  auto sim = Simulator::Create(cfg);
  ASSERT_TRUE(sim.ok());
  std::vector<FrameTruth> truth;
  ASSERT_TRUE((*sim)
                  ->Run(Ignore,
                        [&](const v1::DriveLogFrame&, const FrameTruth& t) {
                          truth.push_back(t);
                          return Status::Ok();
                        })
                  .ok());
  ASSERT_GT(truth.size(), 900u);
  double max_dp = 0, max_da = 0;
  for (size_t k = 0; k + 1 < truth.size(); ++k) {
    const FrameTruth &a = truth[k], &b = truth[k + 1];
    const Eigen::Quaterniond qa(a.T_world_sensor.linear()), qb(b.T_world_sensor.linear());
    for (int i = 1; i < 10; ++i) {
      const double w = i / 10.0, t = a.time_s + w * (b.time_s - a.time_s);
      const core::Pose exact = (*sim)->SensorPose(t);
      const Vec3 p = (1 - w) * a.T_world_sensor.translation() + w * b.T_world_sensor.translation();
      max_dp = std::max(max_dp, (p - exact.translation()).norm());
      max_da = std::max(max_da, core::RotationAngle(qa.slerp(w, qb).toRotationMatrix(), exact.linear()));
    }
  }
  EXPECT_LT(max_dp, 0.002);
  EXPECT_LT(max_da, 0.015 * M_PI / 180.0);
  std::printf("interpolation error: %.3f mm, %.5f deg\n", max_dp * 1e3, max_da * 180 / M_PI);
}

class ChangedWorldTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    SimConfig cfg = NoiseFree(SmallConfig("changed", 200.0));
    cfg.lidar.azimuth_resolution_deg = 2.0;
    changed_ = Simulator::Create(cfg).value().release();
    cfg.scenario = Scenario{};
    base_ = Simulator::Create(cfg).value().release();
  }
  static void TearDownTestSuite() {
    delete changed_;
    delete base_;
  }
  static Simulator* changed_;
  static Simulator* base_;
};
Simulator* ChangedWorldTest::changed_ = nullptr;
Simulator* ChangedWorldTest::base_ = nullptr;

TEST_F(ChangedWorldTest, ChangeRecordsMatchTheTwoWorlds) {
  const Simulator& s = *changed_;
  std::set<std::string> seen;
  for (const auto& ch : s.changes()) {
    seen.insert(std::string(ChangeTypeName(ch.type)) + ":" + std::string(ObjectKindName(ch.kind)));
    const WorldObject* in_base = s.base_world().FindObject(ch.base_object_id);
    const WorldObject* in_changed_old = s.world().FindObject(ch.base_object_id);
    const WorldObject* added = s.world().FindObject(ch.changed_object_id);
    switch (ch.type) {
      case ChangeType::kRemoved:
        EXPECT_TRUE(in_base && !in_changed_old && !added);
        break;
      case ChangeType::kMoved:
        EXPECT_TRUE(in_base && !in_changed_old && added);
        EXPECT_GT((ch.after.center - ch.before.center).norm(), 7.0);
        break;
      case ChangeType::kExtended:
        EXPECT_TRUE(in_base && in_changed_old && added);
        break;
      case ChangeType::kAdded:
        EXPECT_TRUE(!in_base && added);
        break;
    }
    if (added) {
      EXPECT_EQ(s.base_world().FindObject(ch.changed_object_id), nullptr);
    }
    EXPECT_GT(ch.volume_m3, 0.0);
    EXPECT_GE(ch.s, 0.0);
    EXPECT_LE(ch.s, s.route().length());
  }
  for (const char* want :
       {"extended:building", "removed:building", "removed:pole", "removed:sign", "moved:parked_car", "added:barrier"}) {
    EXPECT_TRUE(seen.count(want)) << want;
  }
  // Everything else is untouched.
  EXPECT_EQ(s.base_world().objects().size() + 2 /* annex, barrier */,
            s.world().objects().size() + 3 /* building, pole, sign */);
}

TEST_F(ChangedWorldTest, MaskVoxelsAreOccupiedInOneWorldAndFreeInTheOther) {
  const Simulator& s = *changed_;
  const ChangeMask& mask = s.change_mask();
  ASSERT_EQ(mask.regions.size(), s.changes().size());
  std::set<VoxelKey> added, removed;
  for (const auto& v : mask.voxels) (v.change == VoxelChange::kAdded ? added : removed).insert({v.ix, v.iy, v.iz});
  for (const auto& r : mask.regions) {
    const ChangeRecord& ch = s.changes()[r.change_id];
    if (ch.type == ChangeType::kRemoved || ch.type == ChangeType::kMoved) {
      EXPECT_GT(r.removed_voxels, 0u);
    }
    if (ch.type != ChangeType::kRemoved) {
      EXPECT_GT(r.added_voxels, 0u);
    }
    for (const Aabb& box : r.boxes) {
      const auto occ_b = OccupiedVoxels(s.base_world(), box, mask.resolution_m);
      const auto occ_c = OccupiedVoxels(s.world(), box, mask.resolution_m);
      std::set<VoxelKey> b, c;
      for (const auto& k : occ_b) b.insert({k.x(), k.y(), k.z()});
      for (const auto& k : occ_c) c.insert({k.x(), k.y(), k.z()});
      for (const auto& v : mask.voxels) {
        if (v.change_id != r.change_id) continue;
        const VoxelKey k{v.ix, v.iy, v.iz};
        if (!box.Contains((Vec3(v.ix, v.iy, v.iz) + Vec3::Constant(0.5)) * mask.resolution_m)) continue;
        if (v.change == VoxelChange::kRemoved) {
          EXPECT_TRUE(b.count(k) && !c.count(k));
        } else {
          EXPECT_TRUE(c.count(k) && !b.count(k));
        }
      }
    }
  }
  // A removed object's surface voxels (its own samples above the terrain) are all in the mask
  // as removed, or still occupied by something else in the changed world.
  for (const auto& ch : s.changes()) {
    if (ch.type != ChangeType::kRemoved) continue;
    const WorldObject* o = s.base_world().FindObject(ch.base_object_id);
    ASSERT_NE(o, nullptr);
    size_t total = 0, in_mask = 0;
    for (const auto& p : o->primitives) {
      std::vector<Vec3> pts;
      SampleSurface(p, 0.1, &pts);
      for (const auto& x : pts) {
        if (x.z() < s.ground().Height(x.x(), x.y()) || s.base_world().InsideAny(x, nullptr, 1e-6)) continue;
        ++total;
        in_mask += removed.count(Voxel(x, mask.resolution_m));
      }
    }
    ASSERT_GT(total, 0u);
    // Not 100 %: the voxels at a pole's or sign's foot also hold the sidewalk's top, so they
    // stay occupied.
    EXPECT_GT(static_cast<double>(in_mask) / total, 0.8) << ObjectKindName(ch.kind);
  }
}

TEST_F(ChangedWorldTest, DrivesSeeTheChangesWhereTheMaskSaysAndObservationsCountThem) {
  const ChangeMask& mask = changed_->change_mask();
  const double res = mask.resolution_m;
  std::set<VoxelKey> added, removed;
  for (const auto& v : mask.voxels) (v.change == VoxelChange::kAdded ? added : removed).insert({v.ix, v.iy, v.iz});
  std::set<uint32_t> removed_ids, new_ids;
  for (const auto& ch : changed_->changes()) {
    if (ch.type == ChangeType::kRemoved || ch.type == ChangeType::kMoved) removed_ids.insert(ch.base_object_id);
    if (ch.changed_object_id != kNoObject) new_ids.insert(ch.changed_object_id);
  }
  // Base drive: returns on objects that the changed world lost fall in removed voxels.
  size_t on_removed = 0, in_removed = 0, in_added = 0;
  auto rb = base_->Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth& t) {
    for (const auto& w : WorldPoints(*base_, f, t)) {
      if (!removed_ids.count(w.object)) continue;
      ++on_removed;
      in_removed += removed.count(Voxel(w.p, res));
      in_added += added.count(Voxel(w.p, res));
    }
    return Status::Ok();
  });
  ASSERT_TRUE(rb.ok());
  ASSERT_GT(on_removed, 200u);
  EXPECT_GT(static_cast<double>(in_removed) / on_removed, 0.9);
  // Surface slivers thinner than the res / 4 sampling in a voxel can be missed: a few returns only.
  EXPECT_LE(in_added, on_removed / 100);
  // Changed drive: no return inside a removed voxel; returns on new objects in added voxels.
  size_t in_removed_c = 0, on_new = 0, on_new_added = 0;
  std::map<VoxelKey, uint32_t> hits_per_added;
  auto rc = changed_->Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth& t) {
    for (const auto& w : WorldPoints(*changed_, f, t)) {
      const VoxelKey k = Voxel(w.p, res);
      in_removed_c += removed.count(k);
      if (added.count(k)) hits_per_added[k]++;
      if (!new_ids.count(w.object)) continue;
      ++on_new;
      on_new_added += added.count(k);
    }
    return Status::Ok();
  });
  ASSERT_TRUE(rc.ok());
  EXPECT_LE(in_removed_c, rc->points / 100000);  // float32 rounding at voxel faces only
  ASSERT_GT(on_new, 200u);
  EXPECT_GT(static_cast<double>(on_new_added) / on_new, 0.9);
  // The drive's observation counts of added voxels are its returns inside them.
  uint64_t counted = 0, recounted = 0;
  for (const auto& v : rc->mask.voxels) {
    if (v.change != VoxelChange::kAdded) continue;
    counted += v.observations;
    auto it = hits_per_added.find({v.ix, v.iy, v.iz});
    recounted += it == hits_per_added.end() ? 0 : it->second;
  }
  ASSERT_GT(counted, 100u);
  EXPECT_NEAR(static_cast<double>(recounted) / counted, 1.0, 0.01);
  // And removed voxels that the drive saw through were counted.
  uint32_t observed_removed = 0;
  for (const auto& r : rc->mask.regions) observed_removed += r.observed_removed;
  EXPECT_GT(observed_removed, 20u);
}

TEST_F(ChangedWorldTest, TheBaseDriveCountsWhatTheMapWillKnowOfEachMaskVoxel) {
  SimConfig cfg = base_->config();
  cfg.observe_changes_from_base = true;
  auto sim = Simulator::Create(cfg);
  ASSERT_TRUE(sim.ok()) << sim.status().message();
  const Simulator& s = **sim;
  // The same mask as the changed scenario's, and the drive is still the base world's.
  const ChangeMask& want = changed_->change_mask();
  ASSERT_EQ(s.change_mask().voxels.size(), want.voxels.size());
  for (size_t i = 0; i < want.voxels.size(); ++i) {
    const MaskVoxel &a = s.change_mask().voxels[i], &b = want.voxels[i];
    ASSERT_TRUE(a.ix == b.ix && a.iy == b.iy && a.iz == b.iz && a.change == b.change && a.change_id == b.change_id);
  }
  EXPECT_EQ(s.world().objects().size(), base_->world().objects().size());
  const double res = want.resolution_m;
  std::map<VoxelKey, uint32_t> hits;  // base-drive static returns per voxel
  std::string bytes_with, bytes_without;
  auto r = s.Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth& t) {
    bytes_with += f.SerializeAsString();
    for (const auto& w : WorldPoints(s, f, t)) hits[Voxel(w.p, res)]++;
    return Status::Ok();
  });
  ASSERT_TRUE(r.ok()) << r.status().message();
  auto r0 = base_->Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth&) {
    bytes_without += f.SerializeAsString();
    return Status::Ok();
  });
  ASSERT_TRUE(r0.ok());
  EXPECT_EQ(bytes_with, bytes_without);
  EXPECT_TRUE(r0->mask.voxels.empty());
  // Removed voxels (surface in the base world): the base drive's returns inside them. Added
  // voxels (empty in the base world): never hit, and some were seen through (the barrier's place
  // on the road, the annex's beside the facade).
  uint64_t counted = 0, recounted = 0;
  uint32_t added_known = 0, removed_known = 0;
  uint64_t hits_in_added = 0;
  for (const auto& v : r->mask.voxels) {
    auto it = hits.find({v.ix, v.iy, v.iz});
    const uint32_t h = it == hits.end() ? 0 : it->second;
    if (v.change == VoxelChange::kRemoved) {
      counted += v.observations;
      recounted += h;
      removed_known += v.observations > 0;
    } else {
      added_known += v.observations > 0;
      hits_in_added += h;
    }
  }
  ASSERT_GT(counted, 100u);
  EXPECT_NEAR(static_cast<double>(recounted) / counted, 1.0, 0.01);
  EXPECT_LE(hits_in_added, counted / 100);  // surface slivers at voxel faces only
  EXPECT_GT(removed_known, 20u);
  EXPECT_GT(added_known, 20u);
  uint32_t observed_added = 0;
  for (const auto& g : r->mask.regions) observed_added += g.observed_added;
  EXPECT_EQ(observed_added, added_known);
  // Meaningless for the changed scenario.
  SimConfig bad = changed_->config();
  bad.observe_changes_from_base = true;
  EXPECT_EQ(Simulator::Create(bad).status().code(), StatusCode::kInvalidArgument);
}

TEST(DynamicScenario, DynamicPointsLieOnActorsAndStaticOnesDoNot) {
  SimConfig cfg = NoiseFree(SmallConfig("dynamic", 150.0));
  cfg.lidar.azimuth_resolution_deg = 2.0;
  cfg.actors.actors_per_km = 150;
  // A sensor turned and tilted on its mount: the extrinsics must be honoured everywhere.
  cfg.lidar.mount_yaw = 1.2, cfg.lidar.mount_pitch = 0.14, cfg.lidar.mount_roll = 0.05;
  auto sim = Simulator::Create(cfg);
  ASSERT_TRUE(sim.ok());
  const ActorSet& actors = (*sim)->actors();
  ASSERT_GE(actors.size(), 15u);
  std::map<uint32_t, size_t> index;
  for (size_t i = 0; i < actors.size(); ++i) index[actors.actors()[i].id] = i;
  size_t dynamic = 0, static_near = 0, statics = 0, occluded = 0;
  std::map<ObjectKind, size_t> per_kind;
  auto r = (*sim)->Run(Ignore, [&](const v1::DriveLogFrame& f, const FrameTruth& t) {
    std::vector<ActorState> states(actors.size());
    double states_t = -1.0;
    for (const auto& w : WorldPoints(**sim, f, t)) {
      if (w.t != states_t) {  // actor states at this column's time
        for (size_t i = 0; i < actors.size(); ++i) states[i] = actors.State(i, w.t);
        states_t = w.t;
      }
      if (w.label == 2) {
        ++dynamic;
        auto it = index.find(w.object);
        EXPECT_NE(it, index.end());
        if (it == index.end()) continue;
        const Actor& a = actors.actors()[it->second];
        per_kind[a.kind]++;
        EXPECT_TRUE(NearActor(a, states[it->second], w.p, 0.01)) << "actor " << a.id << " t " << w.t;
      } else {
        ++statics;
        EXPECT_EQ(index.count(w.object), 0u);
        // Static returns are never inside an actor (by more than 2 cm) at their time, and no actor
        // stood between the sensor and them (no actor was missed by the ray caster).
        if (statics % 5 != 0) continue;
        const Vec3 dir = (w.p - w.origin).normalized();
        const double range = (w.p - w.origin).norm();
        for (size_t i = 0; i < actors.size(); ++i) {
          const ActorState& st = states[i];
          if (!st.active || (st.position - w.origin).norm() > range + 10.0) continue;
          if ((st.position - w.p).norm() < 5.0 && NearActor(actors.actors()[i], st, w.p, -0.02)) ++static_near;
          double tt;
          Vec3 n;
          const Primitive* prim;
          if (IntersectActor(actors.actors()[i], st, w.origin, dir, 1e-6, range - 0.01, &tt, &n, &prim)) ++occluded;
        }
      }
    }
    EXPECT_EQ(t.dynamic_points,
              static_cast<uint32_t>(std::count_if(f.points().labels().begin(), f.points().labels().end(),
                                                  [](char c) { return c == 2; })));
    return Status::Ok();
  });
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->dynamic_points, dynamic);
  EXPECT_GT(dynamic, 500u);
  EXPECT_EQ(static_near, 0u);
  EXPECT_EQ(occluded, 0u);
  for (ObjectKind k : {ObjectKind::kCar, ObjectKind::kCyclist, ObjectKind::kPedestrian}) {
    EXPECT_GT(per_kind[k], 0u) << ObjectKindName(k);
  }
}

TEST(DynamicScenario, ActorsKeepClearOfTheEgoVehicle) {
  SimConfig cfg = SmallConfig("dynamic", 1000.0);
  cfg.actors.actors_per_km = 60;
  auto sim = Simulator::Create(cfg);
  ASSERT_TRUE(sim.ok());
  const ActorSet& actors = (*sim)->actors();
  ASSERT_GE(actors.size(), 50u);
  for (double t = 0; t < (*sim)->trajectory().Duration(); t += 0.1) {
    const core::Pose T = (*sim)->VehiclePose(t).inverse();
    for (size_t i = 0; i < actors.size(); ++i) {
      const ActorState st = actors.State(i, t);
      if (!st.active) continue;
      const Vec3 p = T * st.position;  // in the ego frame (x forward from the rear axle)
      const bool in_ego_box = p.x() > -2.5 && p.x() < 5.5 && std::abs(p.y()) < 1.9;
      ASSERT_FALSE(in_ego_box) << ObjectKindName(actors.actors()[i].kind) << " at t " << t << ": " << p.transpose();
    }
  }
}

}  // namespace
}  // namespace hdmap::tools::sim
