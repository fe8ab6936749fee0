// Map directories (tools/import map_dir.hpp): write → read round trip bit for bit, the commit point,
// strict map.yaml parsing, and damaged or foreign tiles.
#include <gtest/gtest.h>

#include <filesystem>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/import/tile_accumulator.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"
#include "import_fixtures.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;

MapDirInfo Info() {
  MapDirInfo info;
  info.map_id = "street";
  info.frame = "street_world";
  info.source = "map_dir_test";
  info.projector.projector_type = core::ProjectorType::kLocalCartesian;
  info.projector.map_origin = {48.98, 8.39, 112.5};
  return info;
}

std::map<core::TileKey, core::Tile> StreetTiles(const core::TileConfig& config) {
  std::map<core::TileKey, core::Tile> tiles;
  core::InsertIntoTiles(testing::StreetScene(3), "job-a", config, &tiles);
  core::InsertIntoTiles(testing::StreetScene(4), "job-b", config, &tiles);
  return tiles;
}

TEST(MapDir, RoundTripIsBitExact) {
  testing::TempDir tmp;
  const std::string dir = tmp.path() + "/map";
  const MapDirInfo info = Info();
  const auto tiles = StreetTiles(info.tiles);
  ASSERT_GE(tiles.size(), 4u);  // the scene straddles the tiles around the origin
  auto w = MapDirWriter::Create(dir, info);
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  for (const auto& [k, t] : tiles) ASSERT_TRUE((*w)->WriteTile(t).ok());
  // Not a map until Finish: map.yaml is the commit point.
  EXPECT_EQ(MapDir::Open(dir).status().code(), StatusCode::kNotFound);
  ASSERT_TRUE((*w)->Finish().ok());
  EXPECT_EQ((*w)->WriteTile(tiles.begin()->second).code(), StatusCode::kFailedPrecondition);

  auto m = MapDir::Open(dir);
  ASSERT_TRUE(m.ok()) << m.status().ToString();
  EXPECT_EQ(m->info().map_id, "street");
  EXPECT_EQ(m->info().frame, "street_world");
  EXPECT_EQ(m->info().source, "map_dir_test");
  EXPECT_EQ(m->info().projector, info.projector);
  EXPECT_EQ(m->info().tiles.ndt_resolutions, info.tiles.ndt_resolutions);
  ASSERT_EQ(m->tiles().size(), tiles.size());
  for (const auto& [k, t] : tiles) {
    ASSERT_TRUE(m->Contains(k));
    auto loaded = m->LoadTile(k);
    ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
    EXPECT_TRUE(loaded->Equals(t)) << TileFileName(k);
    EXPECT_EQ(loaded->provenance().at("job-a") + loaded->provenance().at("job-b"),
              t.provenance().at("job-a") + t.provenance().at("job-b"));
  }
  // The projector file is Autoware's format, readable on its own.
  auto proj = ReadProjectorInfoFile(dir + "/map_projector_info.yaml");
  ASSERT_TRUE(proj.ok());
  EXPECT_EQ(*proj, info.projector);
  // A box query returns exactly the overlapping tiles.
  auto box = m->LoadTilesInBox(1, 1, 2, 2);
  ASSERT_TRUE(box.ok());
  ASSERT_EQ(box->size(), 1u);
  EXPECT_EQ(box->front().key(), (core::TileKey{0, 0}));
  EXPECT_EQ(m->LoadTile({99, 99}).status().code(), StatusCode::kNotFound);
}

TEST(MapDir, PyramidFromTilesMatchesAPyramidFromThePoints) {
  const core::TileConfig config;
  const auto tiles = StreetTiles(config);
  std::vector<const core::Tile*> ptrs;
  for (const auto& [k, t] : tiles) ptrs.push_back(&t);
  auto pyr = NdtPyramidFromTiles(ptrs);
  ASSERT_TRUE(pyr.ok());
  ASSERT_EQ(pyr->levels().size(), 2u);
  EXPECT_EQ(pyr->levels()[0].resolution(), 2.0);
  EXPECT_EQ(pyr->finest().resolution(), 1.0);
  core::Points all = testing::StreetScene(3);
  const core::Points b = testing::StreetScene(4);
  all.insert(all.end(), b.begin(), b.end());
  auto direct = core::NdtPyramid::Build(all, {2.0, 1.0});
  ASSERT_TRUE(direct.ok());
  EXPECT_EQ(pyr->finest().size(), direct->finest().size());
  EXPECT_EQ(pyr->levels()[0].size(), direct->levels()[0].size());
}

TEST(MapDir, AccumulatorSpillingGivesTheSameTiles) {
  testing::TempDir tmp;
  const MapDirInfo info = Info();
  const core::Points a = testing::StreetScene(5), b = testing::StreetScene(6);
  std::map<core::TileKey, core::Tile> reference;
  core::InsertIntoTiles(a, "j", info.tiles, &reference);
  core::InsertIntoTiles(b, "j", info.tiles, &reference);
  for (size_t resident : {size_t{1}, size_t{2}, size_t{64}}) {
    const std::string dir = tmp.path() + "/m" + std::to_string(resident);
    auto w = MapDirWriter::Create(dir, info);
    ASSERT_TRUE(w.ok());
    TileAccumulator acc(w->get(), resident);
    // Insert in small batches so tiles are evicted and reloaded between batches.
    for (const core::Points* pts : {&a, &b}) {
      for (size_t i = 0; i < pts->size(); i += 997) {
        const core::Points part(pts->begin() + static_cast<long>(i),
                                pts->begin() + static_cast<long>(std::min(pts->size(), i + 997)));
        ASSERT_TRUE(acc.Insert(part, "j").ok());
      }
    }
    EXPECT_LE(acc.resident_tiles(), resident);
    if (resident < reference.size()) {
      EXPECT_GT(acc.spills(), 0u);
      EXPECT_GT(acc.reloads(), 0u);
    }
    ASSERT_TRUE(acc.Flush().ok());
    ASSERT_TRUE((*w)->Finish().ok());
    auto m = MapDir::Open(dir);
    ASSERT_TRUE(m.ok());
    ASSERT_EQ(m->tiles().size(), reference.size());
    for (const auto& [k, t] : reference) {
      auto loaded = m->LoadTile(k);
      ASSERT_TRUE(loaded.ok());
      // Sums are added in the same order per voxel, so the tiles agree bit for bit.
      EXPECT_TRUE(loaded->Equals(t)) << "resident " << resident << " tile " << TileFileName(k);
    }
  }
}

TEST(MapDir, ExistingMapNeedsOverwrite) {
  testing::TempDir tmp;
  const std::string dir = tmp.path() + "/map";
  const MapDirInfo info = Info();
  const auto tiles = StreetTiles(info.tiles);
  {
    auto w = MapDirWriter::Create(dir, info);
    ASSERT_TRUE(w.ok());
    for (const auto& [k, t] : tiles) ASSERT_TRUE((*w)->WriteTile(t).ok());
    ASSERT_TRUE((*w)->Finish().ok());
  }
  EXPECT_EQ(MapDirWriter::Create(dir, info).status().code(), StatusCode::kAlreadyExists);
  MapDirWriterOptions ow;
  ow.overwrite = true;
  auto w = MapDirWriter::Create(dir, info, ow);
  ASSERT_TRUE(w.ok());
  // The old map is gone at once (no stale map.yaml, no stale tiles), even before Finish.
  EXPECT_FALSE(fs::exists(dir + "/map.yaml"));
  EXPECT_TRUE(fs::is_empty(dir + "/tiles"));
  ASSERT_TRUE((*w)->WriteTile(tiles.begin()->second).ok());
  ASSERT_TRUE((*w)->Finish().ok());
  auto m = MapDir::Open(dir);
  ASSERT_TRUE(m.ok());
  EXPECT_EQ(m->tiles().size(), 1u);
}

TEST(MapDir, BadInfoIsRefused) {
  testing::TempDir tmp;
  MapDirInfo info = Info();
  info.map_id = "";
  EXPECT_EQ(MapDirWriter::Create(tmp.path() + "/a", info).status().code(), StatusCode::kInvalidArgument);
  info = Info();
  info.map_id = std::string(256, 'x');
  EXPECT_EQ(MapDirWriter::Create(tmp.path() + "/b", info).status().code(), StatusCode::kInvalidArgument);
  info = Info();
  info.tiles.ndt_resolutions = {3.0};  // does not divide 64
  EXPECT_EQ(MapDirWriter::Create(tmp.path() + "/c", info).status().code(), StatusCode::kInvalidArgument);
  // A tile of another config cannot enter the map.
  info = Info();
  auto w = MapDirWriter::Create(tmp.path() + "/d", info);
  ASSERT_TRUE(w.ok());
  core::TileConfig other;
  other.ndt_resolutions = {4.0};
  EXPECT_EQ((*w)->WriteTile(core::Tile({0, 0}, other)).code(), StatusCode::kInvalidArgument);
}

class MapDirDamage : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = tmp_.path() + "/map";
    auto w = MapDirWriter::Create(dir_, Info());
    ASSERT_TRUE(w.ok());
    for (const auto& [k, t] : StreetTiles(Info().tiles)) ASSERT_TRUE((*w)->WriteTile(t).ok());
    ASSERT_TRUE((*w)->Finish().ok());
    yaml_ = testing::ReadFileText(dir_ + "/map.yaml");
  }
  void WriteYaml(const std::string& text) { testing::WriteText(dir_ + "/map.yaml", text); }
  Status OpenStatus() { return MapDir::Open(dir_).status(); }
  std::string Replace(std::string s, const std::string& a, const std::string& b) {
    const size_t at = s.find(a);
    EXPECT_NE(at, std::string::npos) << a;
    return at == std::string::npos ? s : s.replace(at, a.size(), b);
  }
  testing::TempDir tmp_;
  std::string dir_, yaml_;
};

TEST_F(MapDirDamage, StrictMapYaml) {
  struct Case {
    std::string from, to, expect;
    StatusCode code;
  };
  const std::vector<Case> cases = {
      {"tile_size: 64\n", "tile_size: 64\ncolour: red\n", "colour: unknown key", StatusCode::kInvalidArgument},
      {"tile_size: 64\n", "", "tile_size: missing", StatusCode::kInvalidArgument},
      {"tile_size: 64\n", "tile_size: sixty\n", "tile_size: expected a finite number", StatusCode::kInvalidArgument},
      {"tile_size: 64\n", "tile_size: 63\n", "does not divide", StatusCode::kInvalidArgument},
      {"format: hdmap-map-dir", "format: something-else", "format: expected hdmap-map-dir",
       StatusCode::kInvalidArgument},
      {"format_version: 1", "format_version: 2", "newer than this reader", StatusCode::kUnimplemented},
      {"tile_codec: exact", "tile_codec: compact", "only 'exact'", StatusCode::kInvalidArgument},
      {"ndt_resolutions: [2, 1]", "ndt_resolutions: 2", "ndt_resolutions: expected a list",
       StatusCode::kInvalidArgument},
      {"  - [0, 0,", "  - [0, 0, 12,", "expected [ix, iy, bytes, xxh3]", StatusCode::kInvalidArgument},
      {"tile_size: 64\n", "tile_size: [64\n", "not valid YAML", StatusCode::kInvalidArgument},
  };
  for (const auto& c : cases) {
    WriteYaml(Replace(yaml_, c.from, c.to));
    const Status s = OpenStatus();
    EXPECT_EQ(s.code(), c.code) << c.to << " → " << s.ToString();
    EXPECT_NE(s.message().find(c.expect), std::string::npos) << s.ToString();
  }
  // Hostile nesting never reaches yaml-cpp (which recurses per level).
  WriteYaml(yaml_ + "deep: " + std::string(100000, '[') + "\n");
  EXPECT_NE(OpenStatus().message().find("nested too deeply"), std::string::npos) << OpenStatus().ToString();
  std::string dashes;
  for (int i = 0; i < 50000; ++i) dashes += "- ";
  WriteYaml(yaml_ + "deep:\n" + dashes + "x\n");
  EXPECT_NE(OpenStatus().message().find("nested too deeply"), std::string::npos) << OpenStatus().ToString();
  // A tile listed twice.
  const size_t at = yaml_.find("  - [0, 0,");
  const std::string line = yaml_.substr(at, yaml_.find('\n', at) - at + 1);
  WriteYaml(yaml_ + line);
  EXPECT_NE(OpenStatus().message().find("listed twice"), std::string::npos);
}

TEST_F(MapDirDamage, MissingChangedOrForeignTilesAreReported) {
  auto m = MapDir::Open(dir_);
  ASSERT_TRUE(m.ok());
  const std::string tile = dir_ + "/tiles/0_0.tile";
  const std::string good = testing::ReadFileText(tile);
  // One flipped byte: the listed hash no longer matches.
  std::string bad = good;
  bad[bad.size() / 2] ^= 0x20;
  testing::WriteText(tile, bad);
  Status s = m->LoadTile({0, 0}).status();
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("content hash"), std::string::npos) << s.ToString();
  // Truncated: the size differs from the listing.
  testing::WriteText(tile, good.substr(0, good.size() - 3));
  s = m->LoadTile({0, 0}).status();
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("bytes, map.yaml lists"), std::string::npos) << s.ToString();
  // Missing.
  fs::remove(tile);
  s = m->LoadTile({0, 0}).status();
  EXPECT_EQ(s.code(), StatusCode::kNotFound);
  EXPECT_NE(s.message().find("listed in map.yaml but missing"), std::string::npos) << s.ToString();
  // A valid tile of another map under this name (listing updated so only the header check fires).
  core::Tile t({0, 0}, core::TileConfig{});
  t.InsertPoints(testing::StreetScene(9), "x");
  codec::EncodeOptions eo;
  eo.map_id = "another-map";
  auto blob = codec::EncodeTile(t, eo);
  ASSERT_TRUE(blob.ok());
  testing::WriteText(tile, *blob);
  std::string yaml = yaml_;
  const size_t at = yaml.find("  - [0, 0, ");
  const size_t end = yaml.find('\n', at);
  yaml.replace(at, end - at, "  - [0, 0, " + std::to_string(blob->size()) + ", \"" + codec::ContentHash(*blob) + "\"]");
  WriteYaml(yaml);
  auto m2 = MapDir::Open(dir_);
  ASSERT_TRUE(m2.ok());
  s = m2->LoadTile({0, 0}).status();
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("belongs to map 'another-map'"), std::string::npos) << s.ToString();
}

TEST(MapDir, NotAMapDirectory) {
  testing::TempDir tmp;
  EXPECT_EQ(MapDir::Open(tmp.path() + "/nope").status().code(), StatusCode::kNotFound);
  const Status s = MapDir::Open(tmp.path()).status();
  EXPECT_EQ(s.code(), StatusCode::kNotFound);
  EXPECT_NE(s.message().find("no map.yaml"), std::string::npos);
}

TEST(MapDir, TileFileNames) {
  EXPECT_EQ(TileFileName({0, 0}), "0_0.tile");
  EXPECT_EQ(TileFileName({-3, 12}), "-3_12.tile");
}

}  // namespace
}  // namespace hdmap::tools
