// Deskewing on real KITTI raw scans (udacity_sfnd_kitti of ../shared/data/real: an HDL-64E in a
// city street at 3-6 m/s; KITTI raw scans are not motion compensated). The first frames go through
// the sequence importer twice, with per-point times from the azimuth (`--point-times azimuth`) and
// without, and are read back as the workers read them (FrameMotion from the poses, FramePoints).
// Each scan is registered (NDT, 1 m cells) to the one k frames before it and scored by NVTL. At
// these speeds a sweep skews the scan by 0.3-0.6 m at its seam, and consecutive scans share most
// of their skew, so the gain is small; deskewing the wrong way round costs clearly more, which is
// what pins the sweep convention (clockwise from facing backward) on real data. Skipped without
// the data; read in place.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/tools/import/importers.hpp"
#include "import_fixtures.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {

constexpr int kFrames = 16;

struct Frame {
  hdmap::v1::DriveLogFrame f;
  core::VehicleMotion motion;
};

std::vector<Frame> ImportAndRead(const std::string& dir, const std::string& out, PointTimes times) {
  SequenceImportOptions o;
  o.clouds_dir = dir;
  o.poses_file = dir + "/poses_tum.txt";
  o.log.sync = false;
  o.log.max_frames = kFrames;
  o.log.point_times = times;
  auto r = ImportSequence(o, out);
  EXPECT_TRUE(r.ok()) << r.status().ToString();
  const testing::LogContents log = testing::ReadLog(out);
  std::vector<Frame> frames(log.frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    frames[i].f = log.frames[i];
    frames[i].motion = storage::FrameMotion(log.frames[i], i + 1 < frames.size() ? &log.frames[i + 1] : nullptr,
                                            i > 0 ? frames[i - 1].motion : core::VehicleMotion{});
  }
  return frames;
}

// NVTL of each scan registered to the one k frames before it; `invert` deskews against the motion.
std::vector<double> PairScores(const std::vector<Frame>& frames, const storage::SensorRig& rig, bool invert, size_t k) {
  storage::FramePointOptions po;
  po.min_range_m = 2.0;
  po.max_range_m = 40.0;
  storage::LidarScan scratch;
  std::vector<core::Points> pts(frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    core::VehicleMotion m = frames[i].motion;
    if (invert) m.delta = m.delta.inverse();
    EXPECT_TRUE(storage::FramePoints(frames[i].f, rig, po, m, &pts[i], &scratch).ok());
  }
  core::NdtMapConfig mc;
  mc.resolution_m = 1.0;
  std::vector<double> nvtl;
  for (size_t i = 0; i + k < frames.size(); ++i) {
    auto target = core::NdtMap::Build(pts[i], mc);
    EXPECT_TRUE(target.ok());
    const core::Pose init = storage::PoseFromTransform(frames[i].f.t_local_vehicle()).inverse() *
                            storage::PoseFromTransform(frames[i + k].f.t_local_vehicle());
    auto a = core::Align(*target, core::VoxelDownsample(pts[i + k], 0.5), init);
    EXPECT_TRUE(a.ok());
    nvtl.push_back(a.ok() ? a->nvtl : 0.0);
  }
  return nvtl;
}

double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / static_cast<double>(v.size());
}

TEST(DeskewReal, OnKittiRawScansTheSweepDirectionShowsAndDeskewingCostsNothing) {
  const std::string real = testing::RealDataDir();
  if (real.empty()) GTEST_SKIP() << "../shared/data/real not present";
  const std::string dir = real + "/udacity_sfnd_kitti";
  testing::TempDir tmp;
  const auto timed = ImportAndRead(dir, tmp.path() + "/timed.hdlog", PointTimes::kAzimuth);
  const auto plain = ImportAndRead(dir, tmp.path() + "/plain.hdlog", PointTimes::kNone);
  ASSERT_EQ(timed.size(), static_cast<size_t>(kFrames));
  ASSERT_EQ(plain.size(), timed.size());
  ASSERT_FALSE(timed[0].f.points().time_offsets().empty());
  ASSERT_TRUE(plain[0].f.points().time_offsets().empty());
  for (const auto& fr : timed) ASSERT_TRUE(fr.motion.valid);
  const storage::SensorRig rig = storage::SensorRig::FromHeader(testing::ReadLog(tmp.path() + "/timed.hdlog").header);
  // Scans 0.2 s (k = 1) to 1.2 s (k = 6) apart: 1-5 m of driving between them.
  double sum_deskewed = 0, sum_recorded = 0;
  for (size_t k : {1, 2, 4, 6}) {
    const double deskewed = Mean(PairScores(timed, rig, false, k));
    const double recorded = Mean(PairScores(plain, rig, false, k));
    const double wrong = Mean(PairScores(timed, rig, true, k));
    std::printf(
        "[deskew-real] scans %.1f s apart: mean NVTL %.4f deskewed, %.4f as recorded (%+.2f %%), %.4f "
        "deskewed the wrong way (%+.2f %%)\n",
        0.2 * static_cast<double>(k), deskewed, recorded, 100 * (deskewed / recorded - 1), wrong,
        100 * (wrong / recorded - 1));
    EXPECT_LT(wrong, recorded - 0.005) << k;     // the direction is visible in real data
    EXPECT_GT(deskewed, recorded - 0.005) << k;  // and the right one costs nothing
    if (k > 1) sum_deskewed += deskewed, sum_recorded += recorded;
  }
  EXPECT_GT(sum_deskewed, sum_recorded);  // scans farther apart: deskewed explain each other better
}

}  // namespace
}  // namespace hdmap::tools
