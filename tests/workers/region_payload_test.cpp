// The persisted change-region payload (hdmap/workers/region_payload.hpp): round trip, the golden
// file of its format ("HDRGN1"; HDMAP_WRITE_GOLDEN=1 region_payload_test rewrites it), and
// defensive parsing of damaged bytes.
#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/workers/region_payload.hpp"

namespace hdmap::workers {
namespace {

namespace fs = std::filesystem;
const fs::path kGolden = fs::path(HDMAP_SOURCE_DIR) / "tests" / "workers" / "golden" / "region_payload_v1.bin";

RegionPayload Sample() {
  RegionPayload p;
  core::TrackedRegion& r = p.region;
  r.id = 42;
  r.type = core::ChangeType::kRemoved;
  r.status = core::RegionStatus::kConfirmed;
  r.cells = {{core::VoxelKey(-3, 4, 1), 2}, {core::VoxelKey(-2, 4, 1), 1}, {core::VoxelKey(100, -7, 0), 3}};
  r.bbox_min = core::Vec3(-1.5, 2.0, 0.5);
  r.bbox_max = core::Vec3(50.5, 3.0, 1.0);
  r.cells_added = 0, r.cells_removed = 3, r.cells_changed = 0;
  r.confidence = 0.8125;
  r.supporting_logs = {"log-a", "log-b"};
  r.contradicting_logs = {"log-c"};
  r.first_seen_ns = 1700000000000000000LL;
  r.last_seen_ns = 1700000100000000000LL;
  core::Tile t(core::TileKey{-1, 0}, core::TileConfig{});
  t.InsertPoints({core::Vec3(-1.2, 2.1, 0.6), core::Vec3(-1.3, 2.4, 0.7), core::Vec3(-20.0, 30.0, 1.0)}, "job-1");
  codec::EncodeOptions eo;
  eo.map_id = "golden";
  p.held_tiles[t.key()] = codec::EncodeTile(t, eo).value();
  return p;
}

void ExpectSame(const RegionPayload& a, const RegionPayload& b) {
  EXPECT_EQ(a.region.id, b.region.id);
  EXPECT_EQ(a.region.type, b.region.type);
  EXPECT_EQ(a.region.status, b.region.status);
  ASSERT_EQ(a.region.cells.size(), b.region.cells.size());
  for (size_t i = 0; i < a.region.cells.size(); ++i) {
    EXPECT_EQ(a.region.cells[i].key, b.region.cells[i].key);
    EXPECT_EQ(a.region.cells[i].logs, b.region.cells[i].logs);
  }
  EXPECT_EQ(a.region.bbox_min, b.region.bbox_min);
  EXPECT_EQ(a.region.bbox_max, b.region.bbox_max);
  EXPECT_EQ(a.region.cells_removed, b.region.cells_removed);
  EXPECT_EQ(a.region.confidence, b.region.confidence);
  EXPECT_EQ(a.region.supporting_logs, b.region.supporting_logs);
  EXPECT_EQ(a.region.contradicting_logs, b.region.contradicting_logs);
  EXPECT_EQ(a.region.first_seen_ns, b.region.first_seen_ns);
  EXPECT_EQ(a.region.last_seen_ns, b.region.last_seen_ns);
  EXPECT_EQ(a.held_tiles, b.held_tiles);
  EXPECT_EQ(a.applied, b.applied);
}

TEST(RegionPayload, RoundTrips) {
  const RegionPayload p = Sample();
  auto d = DecodeRegionPayload(EncodeRegionPayload(p));
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  ExpectSame(*d, p);
  RegionPayload applied = p;
  applied.applied = true;
  applied.held_tiles.clear();
  auto d2 = DecodeRegionPayload(EncodeRegionPayload(applied));
  ASSERT_TRUE(d2.ok());
  EXPECT_TRUE(d2->applied);
  EXPECT_TRUE(d2->held_tiles.empty());
}

TEST(RegionPayload, TheGoldenPayloadStillDecodesAndIsWhatTheEncoderWrites) {
  const RegionPayload p = Sample();
  if (std::getenv("HDMAP_WRITE_GOLDEN")) std::ofstream(kGolden, std::ios::binary) << EncodeRegionPayload(p);
  std::ifstream in(kGolden, std::ios::binary);
  ASSERT_TRUE(in) << kGolden;
  const std::string golden((std::istreambuf_iterator<char>(in)), {});
  auto d = DecodeRegionPayload(golden);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  ExpectSame(*d, p);
  EXPECT_TRUE(EncodeRegionPayload(p) == golden) << "the payload bytes changed: version the format (HDRGN2)";
}

TEST(RegionPayload, DamagedBytesAreDataLossNeverACrash) {
  const std::string b = EncodeRegionPayload(Sample());
  EXPECT_EQ(DecodeRegionPayload("").status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(DecodeRegionPayload("HDRGN2" + b.substr(6)).status().code(), StatusCode::kDataLoss);
  for (size_t n = 0; n < b.size(); n += 7) {  // every truncation (in steps)
    EXPECT_EQ(DecodeRegionPayload(b.substr(0, n)).status().code(), StatusCode::kDataLoss) << n;
  }
  EXPECT_EQ(DecodeRegionPayload(b + "x").status().code(), StatusCode::kDataLoss);  // trailing bytes
  std::string bad_type = b;
  bad_type[6 + 8] = 9;  // the type byte after the id
  EXPECT_EQ(DecodeRegionPayload(bad_type).status().code(), StatusCode::kDataLoss);
  std::string huge = b;  // a cell count far beyond the bytes left
  const size_t cells_at = 6 + 8 + 3 + 48 + 12 + 8 + 16;
  const uint32_t n = 0x7fffffff;
  std::memcpy(huge.data() + cells_at, &n, 4);
  EXPECT_EQ(DecodeRegionPayload(huge).status().code(), StatusCode::kDataLoss);
}

}  // namespace
}  // namespace hdmap::workers
