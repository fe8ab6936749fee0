// geoid_file_test: EGM2008 maps with a geoid file. Debian ships no geoid grids, so the tests write
// small but real GeographicLib geoid PGM files (P5 header with Offset/Scale, 16-bit big-endian
// samples) that GeographicLib::Geoid itself parses and interpolates.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "hdmap/tools/geoid_file.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {

using core::ProjectorInfo;
using core::ProjectorType;
using core::Vec3;
using core::VerticalDatum;

// Geoid height N = offset + scale * raw; a constant raw value gives a constant geoid height, which
// GeographicLib's cubic and bilinear fits reproduce exactly (up to rounding).
constexpr double kOffset = -108.0;
constexpr double kScale = 0.003;
constexpr uint16_t kRaw = 48000;  // N = 36 m
constexpr double kGeoidHeightM = kOffset + kScale * kRaw;

// A 90-degree grid: width 4 (360/90, even), height 3 (180/90 + 1, odd), as GeographicLib requires.
std::string WriteGeoidPgm(const std::string& dir, const std::string& name, const std::string& description) {
  const std::string path = (std::filesystem::path(dir) / (name + ".pgm")).string();
  std::ofstream out(path, std::ios::binary);
  out << "P5\n# Description " << description << "\n# Offset " << kOffset << "\n# Scale " << kScale << "\n4 3\n65535\n";
  for (int i = 0; i < 4 * 3; ++i) {
    out.put(static_cast<char>(kRaw >> 8));
    out.put(static_cast<char>(kRaw & 0xff));
  }
  return path;
}

ProjectorInfo Egm(ProjectorType type) {
  ProjectorInfo i;
  i.projector_type = type;
  i.vertical_datum = VerticalDatum::kEgm2008;
  if (type == ProjectorType::kMgrs) {
    i.mgrs_grid = "54SUE";
  } else {
    i.map_origin = {35.6762, 139.6503, 5.0};
  }
  return i;
}

void ExpectError(const Status& s, StatusCode code, const std::string& needle) {
  EXPECT_EQ(s.code(), code) << s.ToString();
  EXPECT_NE(s.message().find(needle), std::string::npos) << "'" << needle << "' not in: " << s.message();
}

TEST(GeoidFile, EgmMapWithoutAGeoidPathFailsClearly) {
  ExpectError(CreateMapProjector(Egm(ProjectorType::kLocalCartesianUtm)).status(), StatusCode::kFailedPrecondition,
              "Debian ships no geoid data");
}

TEST(GeoidFile, ConfiguredButMissingFileFailsClearly) {
  testing::TempDir dir;
  const std::string missing = (std::filesystem::path(dir.path()) / "egm2008-1.pgm").string();
  const Status s = CreateMapProjector(Egm(ProjectorType::kMgrs), missing).status();
  ExpectError(s, StatusCode::kNotFound, missing);
  ExpectError(s, StatusCode::kNotFound, "geographiclib-get-geoids egm2008-1");
  ExpectError(LoadEgm2008GeoidFile(dir.path() + "/egm2008-1.grd").status(), StatusCode::kInvalidArgument, ".pgm");
}

TEST(GeoidFile, RejectsFilesThatAreNotEgm2008Grids) {
  testing::TempDir dir;
  const std::string garbage = (std::filesystem::path(dir.path()) / "egm2008-5.pgm").string();
  {
    std::ofstream out(garbage);
    out << "this is not a PGM file\n";
  }
  ExpectError(LoadEgm2008GeoidFile(garbage).status(), StatusCode::kDataLoss, "not a valid GeographicLib geoid grid");
  // A truncated grid: the header promises 4x3 samples, the file has fewer.
  const std::string good = WriteGeoidPgm(dir.path(), "egm2008-trunc", "EGM2008 test");
  std::filesystem::resize_file(good, std::filesystem::file_size(good) - 5);
  ExpectError(LoadEgm2008GeoidFile(good).status(), StatusCode::kDataLoss, "wrong length");
  const std::string egm96 = WriteGeoidPgm(dir.path(), "egm96-5", "WGS84 EGM96, 5-minute grid");
  ExpectError(LoadEgm2008GeoidFile(egm96).status(), StatusCode::kFailedPrecondition, "not an EGM2008 grid");
  // The name or the description may identify the model.
  EXPECT_TRUE(LoadEgm2008GeoidFile(WriteGeoidPgm(dir.path(), "custom", "WGS84 EGM2008 test grid")).ok());
}

TEST(GeoidFile, ProjectedFramesUseOrthometricHeights) {
  testing::TempDir dir;
  const std::string pgm = WriteGeoidPgm(dir.path(), "egm2008-test", "synthetic constant grid");
  for (const bool in_memory : {false, true}) {
    GeoidFileOptions opt;
    opt.load_into_memory = in_memory;
    auto geoid = LoadEgm2008GeoidFile(pgm, opt);
    ASSERT_TRUE(geoid.ok()) << geoid.status().ToString();
    auto n = (*geoid)->GeoidHeightM(35.68, 139.65);
    ASSERT_TRUE(n.ok());
    EXPECT_NEAR(*n, kGeoidHeightM, 1e-9);
    for (const auto type :
         {ProjectorType::kLocalCartesianUtm, ProjectorType::kTransverseMercator, ProjectorType::kMgrs}) {
      const ProjectorInfo info = Egm(type);
      auto p = CreateMapProjector(info, pgm, opt);
      ASSERT_TRUE(p.ok()) << p.status().ToString();
      EXPECT_NE(p->Describe().find("egm2008-test"), std::string::npos) << p->Describe();
      // z = (h − N) − map_origin.altitude (MGRS: no origin), and back.
      const double h = 80.0;
      auto v = p->Forward(35.69, 139.66, h);
      ASSERT_TRUE(v.ok()) << v.status().ToString();
      EXPECT_NEAR(v->z(), h - kGeoidHeightM - info.map_origin.altitude_m, 1e-9);
      auto g = p->Reverse(*v);
      ASSERT_TRUE(g.ok()) << g.status().ToString();
      EXPECT_NEAR(g->height_m, h, 1e-9);
    }
  }
}

TEST(GeoidFile, LocalCartesianOriginAltitudeIsOrthometric) {
  // The origin's altitude (5 m above the geoid) sits 5 + N above the ellipsoid, where ENU starts.
  testing::TempDir dir;
  const std::string pgm = WriteGeoidPgm(dir.path(), "egm2008-test", "synthetic constant grid");
  auto p = CreateMapProjector(Egm(ProjectorType::kLocalCartesian), pgm);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  auto v = p->Forward(35.6762, 139.6503, 5.0 + kGeoidHeightM);
  ASSERT_TRUE(v.ok());
  EXPECT_LT(v->norm(), 1e-6);
}

TEST(GeoidFile, LookupsAreThreadSafe) {
  // Default mode reads the file lazily through GeographicLib's single-cell cache (under a mutex):
  // threads hopping between cells must all see the right value.
  testing::TempDir dir;
  const std::string pgm = WriteGeoidPgm(dir.path(), "egm2008-test", "synthetic constant grid");
  auto geoid = LoadEgm2008GeoidFile(pgm);
  ASSERT_TRUE(geoid.ok()) << geoid.status().ToString();
  std::vector<int> bad(4, 0);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t) {
    threads.emplace_back([&, t] {
      for (int i = 0; i < 5000; ++i) {
        const double lat = -89.0 + (i * 7 + t * 13) % 178;
        const double lon = (i * 11 + t * 29) % 360 - 180.0;
        auto n = (*geoid)->GeoidHeightM(lat, lon);
        if (!n.ok() || std::abs(*n - kGeoidHeightM) > 1e-9) ++bad[t];
      }
    });
  }
  for (auto& th : threads) th.join();
  for (int t = 0; t < 4; ++t) EXPECT_EQ(bad[t], 0) << "thread " << t;
  ExpectError((*geoid)->GeoidHeightM(91.0, 0.0).status(), StatusCode::kInvalidArgument, "latitude");
}

}  // namespace
}  // namespace hdmap::tools
