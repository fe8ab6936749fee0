// Autoware point cloud maps (tools/import autoware.hpp): the metadata format, importing a tiled PCD
// map the test writes, exporting a map directory and importing the export back, and bad input.
#include <gtest/gtest.h>

#include <filesystem>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "hdmap/tools/cloud_io.hpp"
#include "hdmap/tools/import/autoware.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"
#include "import_fixtures.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using core::Vec3;

core::ProjectorInfo Mgrs() {
  core::ProjectorInfo p;
  p.projector_type = core::ProjectorType::kMgrs;
  p.mgrs_grid = "54SUE";
  return p;
}

// The street scene shifted into an MGRS square, split into 20 m Autoware cells.
struct TiledMap {
  std::string dir;
  core::Points points;  // float-rounded, as the PCDs hold them
  size_t files = 0;
};

const Vec3 kShift(51234.0, 37012.0, 12.0);

TiledMap WriteAutowareMap(const std::string& dir, const std::string& pcd_sub, bool metadata_inside) {
  TiledMap m;
  m.dir = dir;
  testing::Mkdir(dir + "/" + pcd_sub);
  for (const auto& p : testing::StreetScene(21)) m.points.push_back((p + kShift).cast<float>().cast<double>());
  std::map<std::pair<long, long>, core::Points> cells;
  for (const auto& p : m.points)
    cells[{std::lround(std::floor(p.x() / 20)), std::lround(std::floor(p.y() / 20))}].push_back(p);
  std::string meta = "x_resolution: 20.0\ny_resolution: 20.0\n";
  for (const auto& [k, pts] : cells) {
    const std::string name = "cell_" + std::to_string(k.first) + "_" + std::to_string(k.second) + ".pcd";
    if (!WritePcd(dir + "/" + pcd_sub + "/" + name, pts).ok()) throw std::runtime_error("WritePcd");
    meta += name + ": [" + std::to_string(k.first * 20) + ", " + std::to_string(k.second * 20) + "]\n";
    ++m.files;
  }
  testing::WriteText(
      metadata_inside ? dir + "/" + pcd_sub + "/pointcloud_map_metadata.yaml" : dir + "/pointcloud_map_metadata.yaml",
      meta);
  if (!WriteProjectorInfoFile(dir + "/map_projector_info.yaml", Mgrs()).ok()) throw std::runtime_error("projector");
  return m;
}

AutowareImportOptions FastImport() {
  AutowareImportOptions o;
  o.sync = false;
  return o;
}

std::map<core::TileKey, core::Tile> LoadAll(const std::string& dir) {
  std::map<core::TileKey, core::Tile> out;
  auto m = MapDir::Open(dir);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  if (!m.ok()) return out;
  auto tiles = m->LoadAllTiles();
  EXPECT_TRUE(tiles.ok()) << tiles.status().ToString();
  if (!tiles.ok()) return out;
  for (auto& t : *tiles) out.emplace(t.key(), std::move(t));
  return out;
}

TEST(AutowareMetadata, ParsesAutowaresFormat) {
  auto m = ParseAutowareMetadata("x_resolution: 20.0\ny_resolution: 20\nA.pcd: [1200, 2500]\nB.pcd: [1220.5, -2500]\n");
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  EXPECT_EQ(m->x_resolution, 20.0);
  ASSERT_EQ(m->cells.size(), 2u);
  EXPECT_EQ(m->cells[1].file, "B.pcd");
  EXPECT_EQ(m->cells[1].min_x, 1220.5);
  EXPECT_EQ(m->cells[1].min_y, -2500.0);
  // Integral bounds are written as integers: Autoware reads them as int.
  const std::string yaml = AutowareMetadataToYaml(*m);
  EXPECT_NE(yaml.find("\"A.pcd\": [1200, 2500]"), std::string::npos) << yaml;
  EXPECT_NE(yaml.find("x_resolution: 20\n"), std::string::npos) << yaml;
  auto back = ParseAutowareMetadata(yaml);
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->cells[0].min_x, 1200.0);
  struct Case {
    std::string text, expect;
  };
  for (const Case& c :
       std::vector<Case>{{"y_resolution: 20\nA.pcd: [0, 0]\n", "x_resolution: missing"},
                         {"x_resolution: 0\ny_resolution: 20\n", "x_resolution: must be > 0"},
                         {"x_resolution: 20\ny_resolution: 20\nA.pcd: [0]\n", "A.pcd: expected [min_x, min_y]"},
                         {"x_resolution: 20\ny_resolution: 20\nA.pcd: [0, north]\n", "A.pcd[1]: expected"},
                         {"x_resolution: 20\ny_resolution: 20\n../A.pcd: [0, 0]\n", "without a directory"},
                         {"- 1\n- 2\n", "not a YAML mapping"},
                         {"x_resolution: [20\n", "not valid YAML"},
                         {"x_resolution: " + std::string(50000, '{') + "\n", "nested too deeply"}}) {
    const Status s = ParseAutowareMetadata(c.text).status();
    EXPECT_EQ(s.code(), StatusCode::kInvalidArgument) << c.text;
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << s.ToString();
  }
}

TEST(AutowareImport, TiledMapBecomesNdtTiles) {
  testing::TempDir tmp;
  for (const bool inside : {false, true}) {
    const std::string sub = inside ? "pointcloud_map" : "pointcloud_map.pcd";
    const TiledMap src = WriteAutowareMap(tmp.path() + "/aw_" + sub, sub, inside);
    const std::string out = tmp.path() + "/map_" + sub;
    auto r = ImportAutowareMap(src.dir, out, FastImport());
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->files, src.files);
    EXPECT_EQ(r->points, src.points.size());
    EXPECT_EQ(r->points_inserted, src.points.size());
    EXPECT_EQ(r->points_outside_cells, 0u);
    EXPECT_EQ(r->unlisted_files, 0u);
    auto m = MapDir::Open(out);
    ASSERT_TRUE(m.ok());
    EXPECT_EQ(m->info().projector, Mgrs());
    EXPECT_EQ(m->info().map_id, "aw_" + sub);
    // The same statistics as inserting the points directly (sums in another order: to rounding).
    std::map<core::TileKey, core::Tile> ref;
    core::InsertIntoTiles(src.points, "autoware", core::TileConfig{}, &ref);
    const auto got = LoadAll(out);
    ASSERT_EQ(got.size(), ref.size());
    for (const auto& [k, t] : ref) {
      for (size_t layer = 0; layer < 2; ++layer) {
        const auto a = t.SortedCells(layer), b = got.at(k).SortedCells(layer);
        ASSERT_EQ(a.size(), b.size());
        for (size_t i = 0; i < a.size(); ++i) {
          ASSERT_EQ(a[i].key, b[i].key);
          EXPECT_EQ(a[i].stats.count, b[i].stats.count);
          EXPECT_LT((a[i].stats.Mean() - b[i].stats.Mean()).norm(), 1e-9);
        }
      }
      EXPECT_EQ(got.at(k).provenance().at("autoware"), t.provenance().at("autoware"));
    }
  }
}

TEST(AutowareImport, OutsidePointsUnlistedFilesAndSingleFileMaps) {
  testing::TempDir tmp;
  const TiledMap src = WriteAutowareMap(tmp.path() + "/aw", "pointcloud_map.pcd", false);
  // A point far outside its cell, and a PCD file nobody lists.
  const std::string first =
      tmp.path() + "/aw/pointcloud_map.pcd/" +
      ParseAutowareMetadata(testing::ReadFileText(tmp.path() + "/aw/pointcloud_map_metadata.yaml"))->cells[0].file;
  auto pts = ReadCloud(first);
  ASSERT_TRUE(pts.ok());
  pts->points.push_back(kShift + Vec3(500, 500, 0));
  ASSERT_TRUE(WritePcd(first, pts->points).ok());
  ASSERT_TRUE(WritePcd(tmp.path() + "/aw/pointcloud_map.pcd/stray.pcd", {kShift}).ok());
  auto r = ImportAutowareMap(tmp.path() + "/aw", tmp.path() + "/m", FastImport());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->points_outside_cells, 1u);
  EXPECT_EQ(r->unlisted_files, 1u);
  EXPECT_EQ(r->points, src.points.size() + 1);

  // A single pointcloud_map.pcd file and no metadata.
  testing::Mkdir(tmp.path() + "/single");
  ASSERT_TRUE(WritePcd(tmp.path() + "/single/pointcloud_map.pcd", src.points).ok());
  ASSERT_TRUE(WriteProjectorInfoFile(tmp.path() + "/single/map_projector_info.yaml", Mgrs()).ok());
  auto s = ImportAutowareMap(tmp.path() + "/single", tmp.path() + "/m1", FastImport());
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->files, 1u);
  EXPECT_EQ(s->metadata_path, "");
  EXPECT_EQ(s->points, src.points.size());
}

TEST(AutowareImport, BadInput) {
  testing::TempDir tmp;
  WriteAutowareMap(tmp.path() + "/aw", "pointcloud_map.pcd", false);
  const std::string aw = tmp.path() + "/aw";
  auto run = [&](const std::string& out) {
    return ImportAutowareMap(aw, tmp.path() + "/" + out, FastImport()).status();
  };
  ASSERT_TRUE(run("ok").ok());
  EXPECT_EQ(run("ok").code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(ImportAutowareMap(tmp.path() + "/none", tmp.path() + "/x", FastImport()).status().code(),
            StatusCode::kNotFound);
  // A listed file that is missing.
  const std::string meta = testing::ReadFileText(aw + "/pointcloud_map_metadata.yaml");
  testing::WriteText(aw + "/pointcloud_map_metadata.yaml", meta + "gone.pcd: [0, 0]\n");
  Status s = run("a");
  EXPECT_EQ(s.code(), StatusCode::kNotFound);
  EXPECT_NE(s.message().find("lists gone.pcd"), std::string::npos) << s.ToString();
  EXPECT_FALSE(fs::exists(tmp.path() + "/a/map.yaml"));
  // Malformed metadata.
  testing::WriteText(aw + "/pointcloud_map_metadata.yaml", "x_resolution: 20\n");
  s = run("b");
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("y_resolution: missing"), std::string::npos) << s.ToString();
  testing::WriteText(aw + "/pointcloud_map_metadata.yaml", meta);
  // A corrupt PCD.
  const std::string victim = aw + "/pointcloud_map.pcd/" + ParseAutowareMetadata(meta)->cells[0].file;
  testing::WriteText(victim, "not a pcd at all\n");
  s = run("c");
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find(victim), std::string::npos) << s.ToString();
  // No projector file.
  fs::remove(aw + "/map_projector_info.yaml");
  s = run("d");
  EXPECT_EQ(s.code(), StatusCode::kNotFound);
  EXPECT_NE(s.message().find("map_projector_info.yaml"), std::string::npos) << s.ToString();
}

TEST(AutowareExport, SigmaPointsRoundTripTheCells) {
  testing::TempDir tmp;
  // A map directory from the street scene (two tiles across x = 0, y = 0).
  MapDirInfo info;
  info.map_id = "street";
  info.projector = Mgrs();
  std::map<core::TileKey, core::Tile> tiles;
  // The street turned and shifted off the voxel grid: the synthetic surfaces otherwise lie exactly
  // on voxel faces (z = 0, y = ±12), where no point set with a cell's covariance stays inside it.
  const core::Pose T_off = core::PoseFromXyzRpy(0.37, 0.61, 0.23, 0.0, 0.0, 17 * testing::kDeg);
  core::Points scene;
  for (unsigned seed : {31u, 32u}) {
    const auto p = core::Transformed(T_off, testing::StreetScene(seed));
    scene.insert(scene.end(), p.begin(), p.end());
  }
  core::InsertIntoTiles(scene, "job", info.tiles, &tiles);
  {
    MapDirWriterOptions wo;
    wo.sync = false;
    auto w = MapDirWriter::Create(tmp.path() + "/map", info, wo);
    ASSERT_TRUE(w.ok());
    for (const auto& [k, t] : tiles) ASSERT_TRUE((*w)->WriteTile(t).ok());
    ASSERT_TRUE((*w)->Finish().ok());
  }
  AutowareExportOptions eo;
  eo.sync = false;
  auto e = ExportAutowareMap(tmp.path() + "/map", tmp.path() + "/aw", eo);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_EQ(e->resolution_m, 1.0);
  EXPECT_EQ(e->points, 8 * e->cells);
  EXPECT_EQ(e->files, tiles.size());
  size_t cells6 = 0;
  for (const auto& [k, t] : tiles)
    for (const auto& c : t.SortedCells(1)) cells6 += c.stats.count >= 6;
  EXPECT_EQ(e->cells, cells6);
  // Autoware's layout: integer bounds equal to the tile corners, x/y resolution = tile size.
  auto meta = ParseAutowareMetadata(testing::ReadFileText(tmp.path() + "/aw/pointcloud_map_metadata.yaml"));
  ASSERT_TRUE(meta.ok());
  EXPECT_EQ(meta->x_resolution, 64.0);
  EXPECT_EQ(meta->cells.size(), tiles.size());
  for (const auto& c : meta->cells) {
    EXPECT_EQ(c.min_x, std::floor(c.min_x));
    EXPECT_TRUE(tiles.count({static_cast<int>(c.min_x / 64), static_cast<int>(c.min_y / 64)})) << c.file;
    auto cloud = ReadCloud(tmp.path() + "/aw/pointcloud_map.pcd/" + c.file);  // PCL reads it
    ASSERT_TRUE(cloud.ok()) << cloud.status().ToString();
  }
  auto proj = ReadProjectorInfoFile(tmp.path() + "/aw/map_projector_info.yaml");
  ASSERT_TRUE(proj.ok());
  EXPECT_EQ(*proj, Mgrs());

  // Import the export: the finest layer's cells come back (mean and covariance) wherever no
  // sigma point left its voxel.
  auto r = ImportAutowareMap(tmp.path() + "/aw", tmp.path() + "/back", FastImport());
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->points_outside_cells, 0u);
  const auto back = LoadAll(tmp.path() + "/back");
  size_t intact = 0, total = 0;
  double max_mean = 0, max_cov = 0;
  for (const auto& [k, t] : tiles) {
    for (const auto& c : t.SortedCells(1)) {
      if (c.stats.count < 6) continue;
      ++total;
      auto it = back.find(k);
      const core::VoxelStats* s = it == back.end() ? nullptr : it->second.FindStats(1, c.key);
      if (!s || s->count != 8) continue;  // a point left or entered the cell
      const double mean_err = (s->Mean() - c.stats.Mean()).norm();
      const core::Mat3 a = c.stats.Covariance(), b = s->Covariance();
      const double cov_err = (a - b).norm() / a.norm();
      if (mean_err > 1e-4 || cov_err > 1e-3) continue;  // 8 points, but not the right ones
      ++intact;
      max_mean = std::max(max_mean, mean_err);
      max_cov = std::max(max_cov, cov_err);
    }
  }
  const double intact_share = static_cast<double>(intact) / static_cast<double>(total);
  std::printf(
      "sigma-point round trip: %zu of %zu cells intact (%.2f%%), max mean error %.2e m, max covariance error %.2e\n",
      intact, total, 100.0 * intact_share, max_mean, max_cov);
  EXPECT_GT(intact_share, 0.9);
  EXPECT_LT(max_mean, 1e-5);  // float32 coordinates

  // Registration against the re-imported map lands where it lands against the original.
  const core::Pose truth =
      core::PoseFromXyzRpy(0.4, -0.3, 0.05, 0.5 * testing::kDeg, -0.5 * testing::kDeg, 2 * testing::kDeg);
  const core::Points scan =
      core::VoxelDownsample(core::Transformed(truth.inverse() * T_off, testing::StreetScene(33)), 0.3);
  auto pyramid = [](const std::map<core::TileKey, core::Tile>& m) {
    std::vector<const core::Tile*> v;
    for (const auto& [k, t] : m) v.push_back(&t);
    return NdtPyramidFromTiles(v);
  };
  auto p0 = pyramid(tiles), p1 = pyramid(back);
  ASSERT_TRUE(p0.ok() && p1.ok());
  auto a0 = core::Align(*p0, scan, core::Pose::Identity()), a1 = core::Align(*p1, scan, core::Pose::Identity());
  ASSERT_TRUE(a0.ok() && a1.ok());
  EXPECT_TRUE(a1->converged);
  EXPECT_LT(testing::TransErr(a1->transform, truth), 0.02);
  EXPECT_LT(testing::RotErrDeg(a1->transform, truth), 0.1);
  EXPECT_LT(testing::TransErr(a1->transform, a0->transform), 0.01);

  // Mean mode: one point per cell at its mean, with count and covariance fields.
  eo.points = AutowareExportPoints::kMean;
  eo.overwrite = true;
  auto em = ExportAutowareMap(tmp.path() + "/map", tmp.path() + "/aw", eo);
  ASSERT_TRUE(em.ok()) << em.status().ToString();
  EXPECT_EQ(em->points, em->cells);
  const std::string f00 = tmp.path() + "/aw/pointcloud_map.pcd/0_0.pcd";
  const std::string text = testing::ReadFileText(f00);
  EXPECT_NE(text.find("FIELDS x y z count cov_xx cov_xy cov_xz cov_yy cov_yz cov_zz"), std::string::npos);
  auto means = ReadCloud(f00);
  ASSERT_TRUE(means.ok());
  const auto c0 = tiles.at({0, 0}).SortedCells(1);
  size_t first = 0;
  while (c0[first].stats.count < 6) ++first;
  const Vec3 want = (c0[first].key.cast<double>() + Vec3::Constant(0.5)) + c0[first].stats.Mean();
  EXPECT_LT((means->points.front() - want).norm(), 1e-5);
}

TEST(AutowareExport, BadInput) {
  testing::TempDir tmp;
  MapDirInfo info;
  info.map_id = "m";
  info.tiles.tile_size = 7.5;
  info.tiles.ndt_resolutions = {2.5};
  info.tiles.evidence_resolution = 0.5;
  std::map<core::TileKey, core::Tile> tiles;
  core::InsertIntoTiles(testing::StreetScene(41), "j", info.tiles, &tiles);
  {
    auto w = MapDirWriter::Create(tmp.path() + "/map", info);
    ASSERT_TRUE(w.ok()) << w.status().ToString();
    for (const auto& [k, t] : tiles) ASSERT_TRUE((*w)->WriteTile(t).ok());
    ASSERT_TRUE((*w)->Finish().ok());
  }
  AutowareExportOptions eo;
  Status s = ExportAutowareMap(tmp.path() + "/map", tmp.path() + "/aw", eo).status();
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("not a whole number"), std::string::npos) << s.ToString();
  eo.layer = 3;
  EXPECT_EQ(ExportAutowareMap(tmp.path() + "/map", tmp.path() + "/aw", eo).status().code(),
            StatusCode::kInvalidArgument);
  eo = {};
  eo.min_count = 1;
  EXPECT_EQ(ExportAutowareMap(tmp.path() + "/map", tmp.path() + "/aw", eo).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(ExportAutowareMap(tmp.path() + "/nomap", tmp.path() + "/aw", {}).status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace hdmap::tools
