// Map truth on a real drive (issue 20): the KITTI city sequence of ../shared/data/real
// (udacity_sfnd_kitti: 60 HDL-64E scans at 5 Hz with poses, a street with real traffic). The even
// scans build the base map, the odd ones are the later drive (30 frames, ~1.7 m apart), run
// whole and as keyframes every 3.5 m and 5 m. Changes are injected ray-consistently with
// tools/sim/inject.hpp: an added box occludes what the drive saw behind it; a removed box is one
// the map's scans saw (they were occluded by it) and the drive's rays pass through. The boxes
// are placed by a rule (free, observed ground beside the route), not by hand. The drive logs
// carry their poses (T_local_vehicle) and no GNSS, anchored by DriveLogHeader.T_map_local.
// Skipped when the data folder is absent; the data is KITTI's (CC BY-NC-SA): read in place,
// never copied.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/tools/import/map_builder.hpp"
#include "hdmap/tools/import/store_import.hpp"
#include "hdmap/tools/sim/inject.hpp"
#include "hdmap/workers/pipeline.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::workers {
namespace {

namespace fs = std::filesystem;
using core::Pose;
using core::Vec3;
using tools::sim::InjectedBox;

struct RealScan {
  double t = 0;
  Pose T_world_sensor = Pose::Identity();
  std::vector<Vec3> world;  // points in the world frame (frame 0's sensor frame)
  std::vector<float> intensity;
};

// The 60 scans with their poses (poses_tum.txt: `t x y z qx qy qz qw`, T_world_sensor).
std::vector<RealScan> ReadSequence(const std::string& dir) {
  std::vector<RealScan> out;
  std::ifstream poses(dir + "/poses_tum.txt");
  double t, x, y, z, qx, qy, qz, qw;
  while (poses >> t >> x >> y >> z >> qx >> qy >> qz >> qw) {
    RealScan s;
    s.t = t;
    s.T_world_sensor = Pose::Identity();
    s.T_world_sensor.linear() = Eigen::Quaterniond(qw, qx, qy, qz).normalized().toRotationMatrix();
    s.T_world_sensor.translation() = Vec3(x, y, z);
    char name[32];
    std::snprintf(name, sizeof name, "/%06d.bin", static_cast<int>(std::lround(t * 10)));
    std::ifstream bin(dir + name, std::ios::binary);
    std::vector<float> v;
    bin.seekg(0, std::ios::end);
    const auto bytes = static_cast<size_t>(bin.tellg());
    bin.seekg(0);
    v.resize(bytes / 4);
    bin.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(v.size() * 4));
    for (size_t i = 0; i + 3 < v.size(); i += 4) {
      s.world.push_back(s.T_world_sensor * Vec3(v[i], v[i + 1], v[i + 2]));
      s.intensity.push_back(v[i + 3]);
    }
    out.push_back(std::move(s));
  }
  return out;
}

hdmap::v1::Transform ToTransform(const Pose& T) { return storage::TransformFromPose(T); }

// Writes scans as a drive log whose frames carry T_local_vehicle (vehicle = sensor) and no GNSS.
void WriteLog(const std::string& path, const std::string& log_id, const std::vector<const RealScan*>& scans,
              const std::vector<std::vector<Vec3>>& world_points, bool anchored) {
  storage::LogWriterConfig wc;
  wc.sync = false;
  wc.overwrite = true;
  auto w = storage::LogWriter::Open(path, wc);
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  hdmap::v1::DriveLogHeader h;
  h.set_format_version(1);
  h.set_log_id(log_id);
  h.set_vehicle_id("kitti");
  h.set_map_id("kitti");
  h.set_start_time_ns(1'300'000'000'000'000'000LL);
  auto* s = h.add_sensors();
  s->set_id("velodyne");
  s->set_model("Velodyne HDL-64E");
  *s->mutable_t_vehicle_sensor() = ToTransform(Pose::Identity());
  s->set_beams(64);
  s->set_rate_hz(10);
  h.set_local_frame("kitti_city_world");
  h.set_source("udacity_sfnd_kitti with injected changes");
  if (anchored) *h.mutable_t_map_local() = ToTransform(Pose::Identity());
  ASSERT_TRUE((*w)->WriteHeader(h).ok());
  for (size_t i = 0; i < scans.size(); ++i) {
    hdmap::v1::DriveLogFrame f;
    f.set_sensor_id("velodyne");
    f.set_index(i);
    f.set_timestamp_ns(h.start_time_ns() + static_cast<int64_t>(std::llround(scans[i]->t * 1e9)));
    *f.mutable_t_local_vehicle() = ToTransform(scans[i]->T_world_sensor);
    storage::LidarScan scan;
    const Pose T_sensor_world = scans[i]->T_world_sensor.inverse();
    for (size_t k = 0; k < world_points[i].size(); ++k) {
      scan.xyz.push_back((T_sensor_world * world_points[i][k]).cast<float>());
      scan.intensity.push_back(scans[i]->intensity[k]);
    }
    ASSERT_TRUE(storage::PackLidarScan(scan, f.mutable_points()).ok());
    ASSERT_TRUE((*w)->WriteFrame(f).ok());
  }
  ASSERT_TRUE((*w)->Close().ok());
}

core::ProjectorInfo Karlsruhe() {
  core::ProjectorInfo info;
  info.projector_type = core::ProjectorType::kLocalCartesian;
  info.map_origin = {49.011, 8.416, 115.0};
  return info;
}

// Points of the scans inside a box (dilated by `margin` horizontally).
size_t PointsIn(const std::vector<const std::vector<Vec3>*>& clouds, const Vec3& lo, const Vec3& hi, double margin) {
  size_t n = 0;
  for (const auto* c : clouds)
    for (const Vec3& p : *c) {
      n += p.x() >= lo.x() - margin && p.x() <= hi.x() + margin && p.y() >= lo.y() - margin &&
           p.y() <= hi.y() + margin && p.z() >= lo.z() && p.z() <= hi.z();
    }
  return n;
}

// Box placement rule: along the drive at arc lengths `at_m`, beside the route at 3.5–8 m, on
// ground the map's scans observed (≥ 100 points within 0.3 m of the local ground level) where
// nothing stands (no point of any scan from 0.3 m above the ground to 0.5 m above the box top,
// within 0.5 m of it), and 4 m from every box placed before.
struct BoxSpec {
  std::string name;
  Vec3 size;   // x, y, z (m)
  bool added;  // else removed
  double at_m;
  int side;  // +1 left, -1 right
};

std::optional<InjectedBox> Place(const BoxSpec& spec, const std::vector<RealScan>& scans,
                                 const std::vector<const std::vector<Vec3>*>& all,
                                 const std::vector<InjectedBox>& placed) {
  double s = 0;
  for (size_t i = 1; i < scans.size(); ++i) {
    s += (scans[i].T_world_sensor.translation() - scans[i - 1].T_world_sensor.translation()).norm();
    if (s < spec.at_m) continue;
    const Pose& T = scans[i].T_world_sensor;
    for (double lateral = 3.5; lateral <= 8.0; lateral += 0.5) {
      for (double along = -4; along <= 4; along += 1.0) {
        const Vec3 c = T * Vec3(along, spec.side * lateral, 0);
        // Ground level: the 5th percentile of the heights in a 1.5 m column.
        std::vector<double> zs;
        for (const auto* cl : all)
          for (const Vec3& p : *cl)
            if ((p.head<2>() - c.head<2>()).norm() < 1.5) zs.push_back(p.z());
        if (zs.size() < 200) continue;
        std::nth_element(zs.begin(), zs.begin() + zs.size() / 20, zs.end());
        const double ground = zs[zs.size() / 20];
        const Vec3 lo(c.x() - spec.size.x() / 2, c.y() - spec.size.y() / 2, ground);
        const Vec3 hi(c.x() + spec.size.x() / 2, c.y() + spec.size.y() / 2, ground + spec.size.z());
        if (PointsIn(all, lo - Vec3(0, 0, 0.3), Vec3(hi.x(), hi.y(), ground + 0.3), 0) < 100) continue;
        if (PointsIn(all, Vec3(lo.x(), lo.y(), ground + 0.3), hi + Vec3(0, 0, 0.5), 0.5) > 0) continue;
        bool apart = true;
        for (const auto& b : placed) apart = apart && ((b.lo + b.hi) / 2 - (lo + hi) / 2).head<2>().norm() > 4.0;
        if (!apart) continue;
        return InjectedBox{spec.name, lo, hi};
      }
    }
    return std::nullopt;
  }
  return std::nullopt;
}

struct Truth {
  InjectedBox box;
  bool added = true;
  size_t frames_seen = 0;  // frames of the drive variant that saw it (≥ 20 rays into the box)
};

bool Matches(const storage::ChangeRegion& r, const InjectedBox& b) {
  const Vec3 lo = b.lo - Vec3::Constant(0.5), hi = b.hi + Vec3::Constant(0.5);
  const Vec3 c = (r.bbox_min + r.bbox_max) / 2;
  const bool inside = (c.array() >= lo.array()).all() && (c.array() <= hi.array()).all();
  return inside || core::BoxIoU(r.bbox_min, r.bbox_max, b.lo, b.hi) >= 0.1;
}

// Points of the published finest NDT layer with their means inside the box (z from 0.3 m above
// its foot: the ground under it is old surface).
uint64_t MapPointsIn(storage::Stores& s, const InjectedBox& b) {
  storage::TileQuery q;
  q.map_id = "kitti";
  uint64_t n = 0;
  const auto listed = s.tiles->ListTiles(q);
  EXPECT_TRUE(listed.ok());
  for (const auto& t : *listed) {
    auto d = codec::DecodeTile(s.tiles->ReadTileBlob("kitti", t.key, t.version, 1).value());
    EXPECT_TRUE(d.ok());
    if (!d.ok()) continue;
    const size_t finest = d->tile.num_layers() - 1;
    const double res = d->tile.config().ndt_resolutions[finest];
    for (const auto& c : d->tile.SortedCells(finest)) {
      const Vec3 m = (c.key.cast<double>() + Vec3::Constant(0.5)) * res + c.stats.Mean();
      n += (m.array() >= (b.lo + Vec3(0, 0, 0.3)).array()).all() && (m.array() <= b.hi.array()).all() ? c.stats.count
                                                                                                      : 0;
    }
  }
  return n;
}

class RealDriveTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string real = testing::RealDataDir();
    if (real.empty()) return;
    dir_ = new testing::TempDir();
    scans_ = new std::vector<RealScan>(ReadSequence(real + "/udacity_sfnd_kitti"));
  }
  static void TearDownTestSuite() {
    delete scans_;
    delete dir_;
    scans_ = nullptr;
    dir_ = nullptr;
  }
  // The base map `<name>map`, built as `hdmapctl map build` from a log with poses.
  static void BuildBaseMap(const std::string& name, const std::vector<const RealScan*>& scans,
                           const std::vector<std::vector<Vec3>>& points, double voxel_m) {
    const std::string log = dir_->path() + "/" + name + ".hdlog";
    WriteLog(log, "kitti-" + name, scans, points, false);
    tools::MapBuildConfig mb;
    mb.map_id = "kitti";
    mb.pose_source = tools::PoseSource::kLog;
    mb.projector = Karlsruhe();
    mb.min_range_m = 2.0;
    mb.voxel_m = voxel_m;
    auto built = tools::BuildMapFromLog(log, dir_->path() + "/" + name + "map", mb);
    ASSERT_TRUE(built.ok()) << built.status().ToString();
  }
  // A fresh store `name` holding the map directory `map_dir` as map "kitti" (K = 1).
  static storage::Stores OpenStoreWithMap(const std::string& name, const std::string& map_dir,
                                          storage::ReviewPolicy policy) {
    storage::EmbeddedStoreConfig sc;
    sc.root = dir_->path() + "/" + name;
    sc.fsync = false;
    auto stores = storage::OpenEmbeddedStore(sc);
    EXPECT_TRUE(stores.ok()) << stores.status().ToString();
    tools::StoreImportOptions io;
    io.map_id = "kitti";
    io.review_policy = policy;
    auto imported = tools::ImportMapDirIntoStore(dir_->path() + "/" + map_dir, *stores, io);
    EXPECT_TRUE(imported.ok()) << imported.status().ToString();
    return *stores;
  }
  static testing::TempDir* dir_;
  static std::vector<RealScan>* scans_;
};
testing::TempDir* RealDriveTest::dir_ = nullptr;
std::vector<RealScan>* RealDriveTest::scans_ = nullptr;

TEST_F(RealDriveTest, InjectedChangesAreFoundInFullRateAndKeyframeDrivesAndNothingUnreviewedIsPublished) {
  if (!scans_) GTEST_SKIP() << "../shared/data/real not present";
  ASSERT_EQ(scans_->size(), 60u);
  std::vector<const RealScan*> map_scans, drive_scans;
  for (size_t i = 0; i < scans_->size(); ++i) (i % 2 ? drive_scans : map_scans).push_back(&(*scans_)[i]);
  std::vector<const std::vector<Vec3>*> all;
  for (const auto& s : *scans_) all.push_back(&s.world);

  // Four objects of different sizes on both sides, at different places along the drive.
  const std::vector<BoxSpec> specs = {
      {"crate (added)", Vec3(2.0, 1.2, 1.5), true, 8, +1},
      {"kiosk (removed)", Vec3(1.6, 1.6, 2.2), false, 16, -1},
      {"bin (added)", Vec3(1.0, 1.0, 1.2), true, 26, -1},
      {"cabinet (removed)", Vec3(1.2, 0.8, 1.4), false, 34, +1},
  };
  std::vector<InjectedBox> placed;
  std::vector<Truth> truth;
  for (const auto& spec : specs) {
    auto b = Place(spec, *scans_, all, placed);
    ASSERT_TRUE(b.has_value()) << "no free place for " << spec.name;
    placed.push_back(*b);
    truth.push_back({*b, spec.added, 0});
    std::printf("[real] %s at (%.1f %.1f %.1f)-(%.1f %.1f %.1f), %.2f m3\n", spec.name.c_str(), b->lo.x(), b->lo.y(),
                b->lo.z(), b->hi.x(), b->hi.y(), b->hi.z(), (b->hi - b->lo).prod());
  }
  // Removed boxes stand in the map's scans; added ones in the drive's.
  auto inject = [&](const std::vector<const RealScan*>& scans, bool added) {
    std::vector<std::vector<Vec3>> out;
    for (const RealScan* s : scans) {
      std::vector<Vec3> pts = s->world;
      for (const Truth& t : truth)
        if (t.added == added) tools::sim::OccludeWithBox(s->T_world_sensor.translation(), t.box, &pts);
      out.push_back(std::move(pts));
    }
    return out;
  };
  const auto map_points = inject(map_scans, false);
  const auto drive_points = inject(drive_scans, true);

  BuildBaseMap("base", map_scans, map_points, 0.1);
  const core::MapProjector projector = core::MapProjector::Create(Karlsruhe()).value();

  // The drive whole, and as keyframes: a frame each time the vehicle moved `every_m`.
  for (const double every_m : {0.0, 3.5, 5.0}) {
    std::vector<size_t> keep;
    for (size_t i = 0; i < drive_scans.size(); ++i) {
      if (keep.empty() || every_m == 0 ||
          (drive_scans[i]->T_world_sensor.translation() - drive_scans[keep.back()]->T_world_sensor.translation())
                  .norm() >= every_m) {
        keep.push_back(i);
      }
    }
    std::vector<const RealScan*> kept_scans;
    std::vector<std::vector<Vec3>> kept_points;
    for (size_t i : keep) kept_scans.push_back(drive_scans[i]), kept_points.push_back(drive_points[i]);
    // Frames that saw each box: ≥ 20 returns on an added box, ≥ 20 rays through a removed one.
    for (Truth& t : truth) {
      t.frames_seen = 0;
      for (size_t k = 0; k < kept_scans.size(); ++k) {
        std::vector<Vec3> probe = kept_points[k];
        const size_t through = tools::sim::OccludeWithBox(kept_scans[k]->T_world_sensor.translation(), t.box, &probe);
        const size_t on = PointsIn({&kept_points[k]}, t.box.lo + Vec3(0, 0, 0.2), t.box.hi, 0.05);
        t.frames_seen += (t.added ? on : through) >= 20;
      }
    }
    const std::string tag = every_m == 0 ? "full" : "keyframes-" + std::to_string(every_m).substr(0, 3) + "m";
    const std::string log = dir_->path() + "/" + tag + ".hdlog";
    WriteLog(log, "kitti-" + tag, kept_scans, kept_points, true);

    storage::Stores s = OpenStoreWithMap("store-" + tag, "basemap", storage::ReviewPolicy::kReview);
    std::vector<uint64_t> before;
    for (const Truth& t : truth) before.push_back(MapPointsIn(s, t.box));
    ASSERT_TRUE(tools::PutLogIntoStore(s, log, "kitti-" + tag, "kitti", "kitti").ok());
    PipelineInput in{s, s.tiles->GetMap("kitti").value(), projector, "job-" + tag, "kitti-" + tag};
    PipelineConfig cfg;
    cfg.num_threads = 2;
    auto out = RunPipeline(in, cfg, [](const storage::JobProgress&) { return Status::Ok(); });
    ASSERT_TRUE(out.ok()) << tag << ": " << out.status().ToString();
    const auto& st = out->result.stats;
    std::printf("[real] %s: %zu frames, %llu accepted, %zu regions, points: %llu merged, %llu held, %llu withheld\n",
                tag.c_str(), keep.size(), static_cast<unsigned long long>(st.frames_accepted), out->regions.size(),
                static_cast<unsigned long long>(st.points_merged), static_cast<unsigned long long>(st.points_held),
                static_cast<unsigned long long>(st.points_withheld));
    EXPECT_EQ(st.frames_accepted, keep.size()) << tag;
    // Registered within a few cm of the odometry the scans came with (README: its accuracy).
    for (const auto& f : out->result.frames) {
      ASSERT_TRUE(f.alignment.has_value());
      const Pose err = kept_scans[f.index]->T_world_sensor.inverse() * f.alignment->transform;
      EXPECT_LT(err.translation().norm(), 0.10) << tag << " frame " << f.index;
    }
    // Regions at no injected box: real traffic or the scene's own differences between the two
    // interleaved halves.
    size_t false_regions = 0;
    for (const auto& r : out->regions) {
      bool any = false;
      for (const Truth& t : truth) any = any || Matches(r, t.box);
      const Vec3 c = (r.bbox_min + r.bbox_max) / 2;
      std::printf(
          "[real]   %s region type %d at (%.1f %.1f %.1f), box (%.1f %.1f %.1f)-(%.1f %.1f %.1f), %.2f m3, "
          "conf %.2f, %u frames\n",
          any ? "matched" : "FALSE", static_cast<int>(r.type), c.x(), c.y(), c.z(), r.bbox_min.x(), r.bbox_min.y(),
          r.bbox_min.z(), r.bbox_max.x(), r.bbox_max.y(), r.bbox_max.z(), r.volume_m3, r.confidence,
          r.supporting_frames);
      false_regions += !any;
    }
    // None, in every variant. (As 5 m keyframes two small "removed" regions stood where the
    // mapping drive had hit the surface in 1–3 frames only: cluster.removed_min_map_hits.)
    EXPECT_EQ(false_regions, 0u) << tag;
    size_t required = 0, found_required = 0;
    for (size_t i = 0; i < truth.size(); ++i) {
      const Truth& t = truth[i];
      bool found = false;
      for (const auto& r : out->regions) {
        const bool type_ok =
            t.added ? r.type != storage::ChangeType::kRemoved : r.type == storage::ChangeType::kRemoved;
        found = found || (Matches(r, t.box) && type_ok);
      }
      // The mask's cells in the box: how many changed, and the best support (what the region
      // thresholds see).
      size_t cells = 0, changed = 0, disagreeing = 0;
      double best_looks = 0, best_ratio = 0;
      for (const auto& c : out->mask.cells()) {
        const Vec3 ctr = (c.key.cast<double>() + Vec3::Constant(0.5)) * out->mask.resolution();
        if (!((ctr.array() >= t.box.lo.array()).all() && (ctr.array() <= t.box.hi.array()).all())) continue;
        ++cells;
        changed += c.type != core::ChangeType::kNone;
        disagreeing += c.disagrees;
        const double sup = t.added ? c.unexplained_looks : c.crossed_looks;
        best_looks = std::max(best_looks, sup);
        if (c.observed_looks > 0) best_ratio = std::max(best_ratio, sup / c.observed_looks);
      }
      // Points the job merged into the published tiles inside the box (review policy: none
      // should be, until a region there is accepted).
      const uint64_t merged = MapPointsIn(s, t.box) - std::min(MapPointsIn(s, t.box), before[i]);
      std::printf(
          "[real]   %-18s seen in %zu frames: %s (mask: %zu cells, %zu changed, %zu disagreeing, best %.1f looks, "
          "ratio %.2f); %llu new points published\n",
          specs[i].name.c_str(), t.frames_seen, found ? "reported" : "not reported", cells, changed, disagreeing,
          best_looks, best_ratio, static_cast<unsigned long long>(merged));
      // Nothing of an added object reaches the published tiles unreviewed (review policy): the
      // foot of an object, which the map's thick ground Gaussians explain, goes with the cells
      // above it (change.disagree_margin_m).
      if (t.added) {
        EXPECT_LE(merged, 5u) << tag << ": " << specs[i].name << " published unreviewed";
      }
      if ((t.box.hi - t.box.lo).prod() < 1.0 || t.frames_seen < 3) continue;
      ++required;
      found_required += found;
      // Every change of at least 1 m³ seen in 3 frames or more is found, in every variant (the
      // bin at full rate since map surface the mapping drive saw through hides nothing).
      EXPECT_TRUE(found) << tag << ": " << specs[i].name;
    }
    EXPECT_EQ(found_required, required) << tag;
  }
}

// A log with poses but neither GNSS nor an anchor cannot be placed on the map: the job fails,
// naming the frames, and nothing is committed.
TEST_F(RealDriveTest, ALogWithPosesButNoAnchorFailsAndCommitsNothing) {
  if (!scans_) GTEST_SKIP() << "../shared/data/real not present";
  std::vector<const RealScan*> map_scans, drive_scans;
  std::vector<std::vector<Vec3>> map_points, drive_points;
  for (size_t i = 0; i < 20; ++i) {
    (i % 2 ? drive_scans : map_scans).push_back(&(*scans_)[i]);
    (i % 2 ? drive_points : map_points).push_back((*scans_)[i].world);
  }
  BuildBaseMap("small-base", map_scans, map_points, 0.2);
  storage::Stores s = OpenStoreWithMap("store-unanchored", "small-basemap", storage::ReviewPolicy::kAutoMerge);
  const uint64_t version = s.tiles->GetMap("kitti").value().map_version;
  const std::string log = dir_->path() + "/unanchored.hdlog";
  WriteLog(log, "kitti-unanchored", drive_scans, drive_points, false);
  ASSERT_TRUE(tools::PutLogIntoStore(s, log, "kitti-unanchored", "kitti", "kitti").ok());
  PipelineInput in{s, s.tiles->GetMap("kitti").value(), core::MapProjector::Create(Karlsruhe()).value(), "job-u",
                   "kitti-unanchored"};
  PipelineConfig cfg;
  cfg.num_threads = 2;
  auto out = RunPipeline(in, cfg, [](const storage::JobProgress&) { return Status::Ok(); });
  ASSERT_FALSE(out.ok());
  EXPECT_EQ(out.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(out.status().message().find("frames 0-9"), std::string::npos) << out.status().message();
  EXPECT_NE(out.status().message().find("T_map_local"), std::string::npos) << out.status().message();
  EXPECT_EQ(s.tiles->GetMap("kitti").value().map_version, version);
}

}  // namespace
}  // namespace hdmap::workers
