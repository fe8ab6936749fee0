// hdmapctl tiles inspect|export, run as a real process on tile blobs written by storage/codec.
#include <gtest/gtest.h>

#include <pcl/PCLPointCloud2.h>
#include <pcl/io/pcd_io.h>

#include <array>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include <nlohmann/json.hpp>

#include "hdmap/codec/tile_codec.hpp"
#include "testing/scenes.hpp"
#include "testing/cli_run.hpp"
#include "testing/temp_dir.hpp"

namespace {

using hdmap::core::Tile;
using hdmap::core::TileKey;
using hdmap::core::Vec3;
namespace codec = hdmap::codec;

using hdmap::testing::CliRun;
using hdmap::testing::Hdmapctl;

// The synthetic street in tile (1, -1) (x 64..128, y -64..0), two jobs, some evidence.
Tile StreetTile() {
  Tile t(TileKey{1, -1}, {});
  hdmap::core::Points pts = hdmap::testing::StreetScene(3, 0.12);
  for (auto& p : pts) p += Vec3(96, -32, 3);
  hdmap::core::Points a, b;
  for (size_t i = 0; i < pts.size(); ++i) (i % 3 ? a : b).push_back(pts[i]);
  t.InsertPoints(a, "drive-a");
  t.InsertPoints(b, "drive-b");
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> ux(128, 255), uy(-128, -1), uz(0, 20), uc(1, 30);
  for (int i = 0; i < 500; ++i) {
    (void)t.AddEvidence(hdmap::core::VoxelKey(ux(rng), uy(rng), uz(rng)),
                        {static_cast<uint32_t>(uc(rng)), static_cast<uint32_t>(uc(rng)), 1'700'000'000'000'000'000LL + i});
  }
  return t;
}

void WriteFile(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

class TilesFileCli : public ::testing::Test {
 protected:
  void SetUp() override {
    tile_ = std::make_unique<Tile>(StreetTile());
    for (auto p : {codec::Profile::kExact, codec::Profile::kCompact}) {
      codec::EncodeOptions o;
      o.profile = p;
      o.map_id = "street-map";
      auto b = codec::EncodeTile(*tile_, o);
      ASSERT_TRUE(b.ok()) << b.status().ToString();
      (p == codec::Profile::kExact ? exact_ : compact_) = *b;
    }
    exact_path_ = dir_.path() + "/t.exact.tile";
    compact_path_ = dir_.path() + "/t.compact.tile";
    WriteFile(exact_path_, exact_);
    WriteFile(compact_path_, compact_);
  }
  hdmap::testing::TempDir dir_;
  std::unique_ptr<Tile> tile_;
  std::string exact_, compact_, exact_path_, compact_path_;
};

TEST_F(TilesFileCli, InspectJsonDescribesTheExactTile) {
  const CliRun r = Hdmapctl("--json tiles inspect " + exact_path_, dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["magic"], "HDMT");
  EXPECT_EQ(j["format_version"], codec::kFormatVersion);
  EXPECT_EQ(j["profile"], "exact");
  EXPECT_EQ(j["map_id"], "street-map");
  EXPECT_EQ(j["key"], nlohmann::json({1, -1}));
  EXPECT_EQ(j["tile_size"], 64.0);
  EXPECT_EQ(j["tile_bbox"], nlohmann::json({64.0, -64.0, 128.0, 0.0}));
  EXPECT_EQ(j["bytes"], exact_.size());
  EXPECT_EQ(j["content_hash"], codec::ContentHash(exact_));
  auto h = codec::ReadHeader(exact_);
  ASSERT_TRUE(h.ok());
  char hash[17];
  std::snprintf(hash, sizeof(hash), "%016llx", static_cast<unsigned long long>(h->payload_hash));
  EXPECT_EQ(j["payload_hash"], hash);
  EXPECT_EQ(j["header_bytes"], h->header_size);
  EXPECT_EQ(j["payload_bytes"], h->payload_size);
  ASSERT_EQ(j["layers"].size(), 2u);
  for (size_t li = 0; li < 2; ++li) {
    const auto& l = j["layers"][li];
    EXPECT_EQ(l["resolution"], tile_->config().ndt_resolutions[li]);
    EXPECT_EQ(l["cells"], tile_->NumCells(li));
    uint64_t points = 0;
    const double res = tile_->config().ndt_resolutions[li];
    Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e9), hi = -lo;
    for (const auto& c : tile_->SortedCells(li)) {
      points += c.stats.count;
      lo = lo.cwiseMin(c.key.cast<double>() * res);
      hi = hi.cwiseMax((c.key.cast<double>() + Vec3::Ones()) * res);
    }
    EXPECT_EQ(l["points"], points);
    ASSERT_EQ(l["bbox"].size(), 6u);
    for (int k = 0; k < 3; ++k) {
      EXPECT_DOUBLE_EQ(l["bbox"][k].get<double>(), lo[k]);
      EXPECT_DOUBLE_EQ(l["bbox"][k + 3].get<double>(), hi[k]);
    }
    EXPECT_GE(lo.x(), 64.0);
    EXPECT_LE(hi.x(), 128.0);
  }
  EXPECT_EQ(j["evidence"]["cells"], tile_->NumEvidence());
  EXPECT_EQ(j["evidence"]["resolution"], 0.5);
  ASSERT_EQ(j["provenance"].size(), 2u);
  EXPECT_EQ(j["provenance"]["drive-a"], tile_->provenance().at("drive-a"));
  EXPECT_EQ(j["provenance"]["drive-b"], tile_->provenance().at("drive-b"));
}

TEST_F(TilesFileCli, InspectCompactTileAndHumanOutput) {
  const CliRun r = Hdmapctl("--json tiles inspect " + compact_path_, dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  auto h = codec::ReadHeader(compact_);
  ASSERT_TRUE(h.ok());
  EXPECT_EQ(j["profile"], "compact");
  EXPECT_EQ(j["evidence"]["cells"], 0u);
  ASSERT_EQ(j["layers"].size(), 2u);
  for (size_t li = 0; li < 2; ++li) {
    EXPECT_EQ(j["layers"][li]["cells"], h->layers[li].cells);
    size_t sent = 0;  // cells under the compact min_count (6) are not sent
    for (const auto& c : tile_->SortedCells(li)) sent += c.stats.count >= 6;
    EXPECT_GT(sent, 0u);
    EXPECT_EQ(h->layers[li].cells, sent);
    EXPECT_GE(j["layers"][li]["min_count"].get<int>(), 6);
  }
  EXPECT_EQ(j["provenance"]["drive-a"], tile_->provenance().at("drive-a"));

  const CliRun t = Hdmapctl("tiles inspect " + compact_path_, dir_.path());
  ASSERT_EQ(t.exit_code, 0) << t.err;
  EXPECT_NE(t.out.find("format v" + std::to_string(codec::kFormatVersion) + ", profile compact, map 'street-map'"),
            std::string::npos)
      << t.out;
  EXPECT_NE(t.out.find("tile (1, -1)"), std::string::npos) << t.out;
  EXPECT_NE(t.out.find("layer 1: 1 m, " + std::to_string(h->layers[1].cells) + " cells"), std::string::npos) << t.out;
  EXPECT_NE(t.out.find("drive-b: " + std::to_string(tile_->provenance().at("drive-b")) + " observations"),
            std::string::npos)
      << t.out;
}

// Reads the PCD and checks it against the cells of `layer` of `tile` (count ≥ min_count).
void ExpectPcdMatches(const std::string& pcd, const Tile& tile, size_t layer, uint64_t min_count, double cov_tol) {
  pcl::PCLPointCloud2 cloud;
  ASSERT_EQ(pcl::io::loadPCDFile(pcd, cloud), 0);
  const std::vector<std::string> names = {"x", "y", "z", "c00", "c01", "c02", "c11", "c12", "c22", "count"};
  ASSERT_EQ(cloud.fields.size(), names.size());
  for (size_t i = 0; i < names.size(); ++i) {
    EXPECT_EQ(cloud.fields[i].name, names[i]);
    EXPECT_EQ(cloud.fields[i].datatype, i + 1 < names.size() ? pcl::PCLPointField::FLOAT32 : pcl::PCLPointField::UINT32);
  }
  ASSERT_EQ(cloud.point_step, 40u);
  const double res = tile.config().ndt_resolutions[layer];
  std::vector<hdmap::core::KeyedStats> cells;
  for (const auto& c : tile.SortedCells(layer))
    if (c.stats.count >= min_count) cells.push_back(c);
  ASSERT_EQ(cloud.width * cloud.height, cells.size());
  for (size_t i = 0; i < cells.size(); ++i) {
    float v[9];
    uint32_t n = 0;
    std::memcpy(v, cloud.data.data() + i * 40, sizeof(v));
    std::memcpy(&n, cloud.data.data() + i * 40 + 36, 4);
    const auto& s = cells[i].stats;
    const Vec3 mean = (cells[i].key.cast<double>() + Vec3::Constant(0.5)) * res + s.Mean();
    const auto cov = s.Covariance();
    EXPECT_EQ(n, s.count) << i;
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(v[k], mean[k], 1e-4) << i;
    const double want[6] = {cov(0, 0), cov(0, 1), cov(0, 2), cov(1, 1), cov(1, 2), cov(2, 2)};
    for (int k = 0; k < 6; ++k) EXPECT_NEAR(v[3 + k], want[k], cov_tol * cov.norm() + 1e-9) << i << " c" << k;
  }
}

TEST_F(TilesFileCli, ExportWritesTheFinestLayerOfAnExactTile) {
  const std::string pcd = dir_.path() + "/fine.pcd";
  const CliRun r = Hdmapctl("--json tiles export " + exact_path_ + " --pcd " + pcd, dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["layer"], 1);
  EXPECT_EQ(j["resolution"], 1.0);
  size_t small = 0;
  for (const auto& c : tile_->SortedCells(1)) small += c.stats.count < 2;
  EXPECT_EQ(j["cells"], tile_->NumCells(1) - small);
  EXPECT_EQ(j["cells_skipped"], small);
  ExpectPcdMatches(pcd, *tile_, 1, 2, 1e-6);
  EXPECT_FALSE(std::filesystem::exists(pcd + ".tmp"));

  // An existing output needs --overwrite; --min-count filters.
  const CliRun again = Hdmapctl("tiles export " + exact_path_ + " --pcd " + pcd + " --layer 0", dir_.path());
  EXPECT_EQ(again.exit_code, 2) << again.err;
  const CliRun over =
      Hdmapctl("tiles export " + exact_path_ + " --pcd " + pcd + " --layer 0 --min-count 10 --overwrite", dir_.path());
  ASSERT_EQ(over.exit_code, 0) << over.err;
  ExpectPcdMatches(pcd, *tile_, 0, 10, 1e-6);
}

TEST_F(TilesFileCli, ExportOfACompactTileMatchesItsDecodedCells) {
  const std::string pcd = dir_.path() + "/coarse.pcd";
  const CliRun r = Hdmapctl("--json tiles export " + compact_path_ + " --pcd " + pcd + " --layer 0", dir_.path());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto d = codec::DecodeTile(compact_);
  ASSERT_TRUE(d.ok());
  EXPECT_EQ(nlohmann::json::parse(r.out)["cells"], d->header.layers[0].cells);
  ExpectPcdMatches(pcd, d->tile, 0, 2, 1e-6);
}

TEST_F(TilesFileCli, BadFilesAreInputErrors) {
  // A flipped payload byte fails the hash; a truncated blob fails the header's size check.
  std::string flipped = compact_;
  flipped[flipped.size() / 2] ^= 0x20;
  WriteFile(dir_.path() + "/flipped.tile", flipped);
  WriteFile(dir_.path() + "/short.tile", exact_.substr(0, exact_.size() - 100));
  WriteFile(dir_.path() + "/text.tile", "not a tile at all\n");
  std::string future = exact_;
  future[4] = 9;  // format version 9
  WriteFile(dir_.path() + "/future.tile", future);
  for (const char* name : {"flipped.tile", "short.tile", "text.tile", "future.tile", "missing.tile"}) {
    const std::string path = dir_.path() + "/" + name;
    const CliRun r = Hdmapctl("--json tiles inspect " + path, dir_.path());
    EXPECT_EQ(r.exit_code, 3) << name << ": " << r.err;
    EXPECT_TRUE(r.out.empty()) << name;
    EXPECT_EQ(r.err.rfind("hdmapctl: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(path), std::string::npos) << r.err;
    const std::string pcd = dir_.path() + "/bad.pcd";
    const CliRun e = Hdmapctl("tiles export " + path + " --pcd " + pcd, dir_.path());
    EXPECT_EQ(e.exit_code, 3) << name << ": " << e.err;
    EXPECT_FALSE(std::filesystem::exists(pcd)) << name;
  }
  const CliRun flipped_run = Hdmapctl("tiles inspect " + dir_.path() + "/flipped.tile", dir_.path());
  EXPECT_NE(flipped_run.err.find("DATA_LOSS"), std::string::npos) << flipped_run.err;
  EXPECT_NE(flipped_run.err.find("hash mismatch"), std::string::npos) << flipped_run.err;
  // A layer the tile does not have is a usage error.
  const CliRun layer = Hdmapctl("tiles export " + exact_path_ + " --pcd " + dir_.path() + "/x.pcd --layer 2", dir_.path());
  EXPECT_EQ(layer.exit_code, 2) << layer.err;
  EXPECT_NE(layer.err.find("2 NDT layers"), std::string::npos) << layer.err;
}

}  // namespace
