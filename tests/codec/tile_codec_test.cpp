#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <random>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/ndt/ndt_matcher.hpp"
#include "testing/scenes.hpp"
#include "testing/temp_dir.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace hdmap::codec {
namespace {

using core::Tile;
using core::TileKey;
using core::Vec3;
namespace fs = std::filesystem;

const fs::path kCodecDir = fs::path(HDMAP_SOURCE_DIR) / "tests" / "codec";

// A realistic tile: the synthetic street (planes, poles, corners) moved into tile (1, -1), plus
// evidence and two jobs of provenance. Deterministic.
Tile StreetTile(unsigned seed = 1) {
  const TileKey key{1, -1};
  Tile t(key, {});
  core::Points pts = testing::StreetScene(seed, 0.1);
  for (auto& p : pts) p += Vec3(96, -32, 3);  // tile (1, -1) spans x 64..128, y -64..0
  std::vector<core::Points> halves(2);
  for (size_t i = 0; i < pts.size(); ++i) halves[i % 2].push_back(pts[i]);
  t.InsertPoints(halves[0], "job-a");
  t.InsertPoints(halves[1], "job-b");
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> ux(128, 255), uy(-128, -1), uz(0, 20), uc(1, 40);
  for (int i = 0; i < 2000; ++i) {
    (void)t.AddEvidence(
        core::VoxelKey(ux(rng), uy(rng), uz(rng)),
        {static_cast<uint32_t>(uc(rng)), static_cast<uint32_t>(uc(rng)), 1'765'000'000'000'000'000LL + i});
  }
  return t;
}

std::string Encode(const Tile& t, Profile p, const std::string& map_id = "map-1") {
  EncodeOptions o;
  o.profile = p;
  o.map_id = map_id;
  auto r = EncodeTile(t, o);
  EXPECT_TRUE(r.ok()) << r.status().ToString();
  return r.ok() ? *r : std::string();
}

TEST(TileCodec, ExactRoundTripIsBitForBit) {
  const Tile t = StreetTile();
  const std::string b = Encode(t, Profile::kExact);
  auto d = DecodeTile(b);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_TRUE(d->tile.Equals(t));
  EXPECT_EQ(d->header.map_id, "map-1");
  EXPECT_EQ(d->header.key, (TileKey{1, -1}));
  EXPECT_EQ(d->header.layers.size(), 2u);
  EXPECT_EQ(d->header.layers[1].cells, t.NumCells(1));
  EXPECT_EQ(d->header.evidence.cells, t.NumEvidence());
  EXPECT_EQ(d->tile.provenance(), t.provenance());
}

// Every cell with ≥ 6 points comes back (and no other), within the accuracy goals per layer:
// mean position error < 2 mm, covariance Frobenius error < 1 %, count within a quarter-octave.
void ExpectCompactAccuracy(const Tile& exact, const Tile& decoded, size_t min_cells_per_layer = 100) {
  ASSERT_EQ(decoded.num_layers(), exact.num_layers());
  for (size_t li = 0; li < exact.num_layers(); ++li) {
    double pos_err = 0, cov_err = 0;
    size_t n = 0;
    for (const auto& c : exact.SortedCells(li)) {
      if (c.stats.count < 6) continue;
      const auto* s = decoded.FindStats(li, c.key);
      ASSERT_NE(s, nullptr) << "layer " << li << " key " << c.key.transpose();
      // Quarter-octaves (within ±9 %: half of 2^¼), rounded to an integer.
      EXPECT_NEAR(double(s->count), double(c.stats.count), 0.1 * c.stats.count + 0.5);
      pos_err += (s->Mean() - c.stats.Mean()).norm();
      const core::Mat3 ca = c.stats.Covariance(), cb = s->Covariance();
      cov_err += (ca - cb).norm() / ca.norm();
      ++n;
    }
    EXPECT_EQ(decoded.NumCells(li), n) << "layer " << li;
    ASSERT_GE(n, min_cells_per_layer) << "layer " << li;
    EXPECT_LT(pos_err / n, 0.002) << "layer " << li;
    EXPECT_LT(cov_err / n, 0.01) << "layer " << li;
  }
}

TEST(TileCodec, CompactMeetsTheAccuracyGoals) {
  const Tile t = StreetTile();
  const std::string b = Encode(t, Profile::kCompact);
  auto d = DecodeTile(b);
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  EXPECT_EQ(d->header.format_version, kFormatVersion);
  EXPECT_EQ(d->tile.NumEvidence(), 0u);  // clients get the NDT layers only
  ExpectCompactAccuracy(t, d->tile);
}

// The 2 m layer travels as residuals against the sum of its 1 m cells: smaller than sending it
// on its own, as accurate, and decoded the same way whatever the layer order in the config.
TEST(TileCodec, CompactPredictsTheCoarseLayerFromTheFineOne) {
  const Tile t = StreetTile();
  EncodeOptions o;
  o.profile = Profile::kCompact;
  o.map_id = "map-1";
  auto predicted = EncodeTile(t, o);
  o.compact.predict_coarse_layers = false;
  auto plain = EncodeTile(t, o);
  ASSERT_TRUE(predicted.ok() && plain.ok());
  const auto hp = ReadHeader(*predicted), hq = ReadHeader(*plain);
  ASSERT_TRUE(hp.ok() && hq.ok());
  EXPECT_LE(hp->layers[1].bytes, hq->layers[1].bytes);  // the same cells; keys as child masks
  EXPECT_LT(hp->layers[0].bytes * 10, hq->layers[0].bytes * 8) << "coarse layer not 20 % smaller";
  auto dq = DecodeTile(*plain);
  ASSERT_TRUE(dq.ok()) << dq.status().ToString();
  ExpectCompactAccuracy(t, dq->tile);
}

// A tile with the given layers, filled with the street scene.
Tile StreetTileWith(const core::TileConfig& cfg) {
  Tile t({0, 0}, cfg);
  core::Points pts = testing::StreetScene(4, 0.1);
  for (auto& p : pts) p += Vec3(20, 20, 2);
  pts.erase(std::remove_if(pts.begin(), pts.end(),
                           [&](const Vec3& p) {
                             return p.x() < 0 || p.y() < 0 || p.x() >= cfg.tile_size || p.y() >= cfg.tile_size;
                           }),
            pts.end());
  t.InsertPoints(pts, "job");
  return t;
}

TEST(TileCodec, CompactLayerChainsAndOtherRatios) {
  core::TileConfig three;  // 4 m from 2 m from 1 m
  three.ndt_resolutions = {4.0, 2.0, 1.0};
  core::TileConfig ratio3;  // 3 m from 1 m (no key masks: those need a ratio of 2)
  ratio3.tile_size = 48;
  ratio3.ndt_resolutions = {3.0, 1.0};
  core::TileConfig unrelated;  // 2 m and 0.8 m: no integer ratio, both plain
  unrelated.tile_size = 16;
  unrelated.ndt_resolutions = {2.0, 0.8};
  unrelated.evidence_resolution = 0.4;
  for (const auto& cfg : {three, ratio3, unrelated}) {
    const Tile t = StreetTileWith(cfg);
    auto d = DecodeTile(Encode(t, Profile::kCompact));
    ASSERT_TRUE(d.ok()) << d.status().ToString();
    ExpectCompactAccuracy(t, d->tile, 20);
  }
}

// Statistics that do not nest (a fine cell without its coarse cell, coarse cells without fine
// ones): keys fall back to the linear form, coarse cells without fine cells are coded against a
// default prediction; everything still comes back.
TEST(TileCodec, CompactLayersThatDoNotNest) {
  const Tile full = StreetTile();
  Tile t(full.key(), full.config());
  const auto coarse = full.SortedCells(0), fine = full.SortedCells(1);
  for (size_t i = 0; i < coarse.size(); ++i) {
    if (i % 3 != 0) {
      ASSERT_TRUE(t.AddStats(0, coarse[i].key, coarse[i].stats).ok());
    }
  }
  for (size_t i = 0; i < fine.size(); ++i) {
    if (i % 4 != 0) {
      ASSERT_TRUE(t.AddStats(1, fine[i].key, fine[i].stats).ok());
    }
  }
  auto d = DecodeTile(Encode(t, Profile::kCompact));
  ASSERT_TRUE(d.ok()) << d.status().ToString();
  ExpectCompactAccuracy(t, d->tile);
}

TEST(TileCodec, CompactConfigIsValidated) {
  const Tile t = StreetTile();
  EncodeOptions o;
  o.profile = Profile::kCompact;
  o.compact.min_count = 1;
  EXPECT_EQ(EncodeTile(t, o).status().code(), StatusCode::kInvalidArgument);
  o.compact.min_count = 6;
  o.compact.coarse_cov_step = 0;
  EXPECT_EQ(EncodeTile(t, o).status().code(), StatusCode::kInvalidArgument);
  o.compact.coarse_cov_step = 0.02;
  o.compact.position_step_m = 5.0;  // coarser than a voxel
  EXPECT_EQ(EncodeTile(t, o).status().code(), StatusCode::kInvalidArgument);
}

TEST(TileCodec, RegistrationAgainstTheCompactTileMatchesTheExactOne) {
  const Tile t = StreetTile();
  auto d = DecodeTile(Encode(t, Profile::kCompact));
  ASSERT_TRUE(d.ok());
  auto exact_map = t.ToNdtMap(1);
  auto compact_map = d->tile.ToNdtMap(1);
  ASSERT_TRUE(exact_map.ok() && compact_map.ok());
  const core::Pose T_true =
      core::Pose(Eigen::Translation3d(96, -32, 3)) * core::PoseFromXyzRpy(0.3, -0.2, 0.05, 0.005, -0.005, 0.01);
  core::Points src = testing::StreetScene(2);
  for (auto& p : src) p += Vec3(96, -32, 3);
  src = core::VoxelDownsample(core::Transformed(T_true.inverse(), src), 0.2);
  const core::Pose init(Eigen::Translation3d(96, -32, 3));
  auto a = core::Align(*exact_map, src, init);
  auto b = core::Align(*compact_map, src, init);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_LT((a->transform.translation() - b->transform.translation()).norm(), 0.005);
  EXPECT_LT(core::RotationAngle(a->transform.linear(), b->transform.linear()), 0.02 * M_PI / 180);
}

TEST(TileCodec, SameContentSameBytes) {
  const Tile t = StreetTile();
  for (Profile p : {Profile::kExact, Profile::kCompact}) {
    const std::string a = Encode(t, p);
    // The same statistics added voxel by voxel in a shuffled order.
    Tile u(t.key(), t.config());
    for (size_t li = 0; li < 2; ++li) {
      auto cells = t.SortedCells(li);
      std::shuffle(cells.begin(), cells.end(), std::mt19937(5));
      for (const auto& c : cells) ASSERT_TRUE(u.AddStats(li, c.key, c.stats).ok());
    }
    auto ev = t.SortedEvidence();
    std::shuffle(ev.begin(), ev.end(), std::mt19937(6));
    for (const auto& e : ev) ASSERT_TRUE(u.AddEvidence(e.key, e.cell).ok());
    for (const auto& [job, n] : t.provenance()) u.AddProvenance(job, n);
    EXPECT_EQ(Encode(u, p), a) << ProfileName(p);
    EXPECT_EQ(ContentHash(Encode(u, p)), ContentHash(a));
    // Different content, different bytes.
    Tile v = u;
    v.AddProvenance("job-c", 1);
    EXPECT_NE(Encode(v, p), a);
  }
}

TEST(TileCodec, CompactIsSmallerThanExact) {
  const Tile t = StreetTile();
  const size_t cells = t.NumCells(0) + t.NumCells(1);
  const std::string c = Encode(t, Profile::kCompact);
  // Goal for real maps: <= 10 bytes per NDT cell (measured in hdmap-bench codec).
  EXPECT_LT(static_cast<double>(c.size()) / cells, 14.0);
  EXPECT_LT(c.size() * 5, Encode(t, Profile::kExact).size());
}

TEST(TileCodec, TruncationAndEveryFlippedByteGiveACleanResult) {
  // A small tile so that flipping every byte stays quick.
  Tile t({0, 0}, {});
  core::Points pts = testing::StreetScene(3, 0.3);
  pts.erase(std::remove_if(pts.begin(), pts.end(),
                           [](const Vec3& p) { return p.x() < 0 || p.y() < 0 || p.x() > 6 || p.y() > 6; }),
            pts.end());
  t.InsertPoints(pts, "job");
  (void)t.AddEvidence(core::VoxelKey(3, 4, 1), {2, 7, 99});
  for (Profile p : {Profile::kExact, Profile::kCompact}) {
    const std::string b = Encode(t, p);
    ASSERT_GT(b.size(), 100u);
    ASSERT_LT(b.size(), 20000u);
    for (size_t n = 0; n < b.size(); ++n) {
      EXPECT_FALSE(DecodeTile(std::string_view(b).substr(0, n)).ok()) << "truncated at " << n;
    }
    DecodeOptions no_hash;
    no_hash.verify_hash = false;
    // Without the hash, Draco's attribute streams are not defended (Debian's Draco decoder can
    // loop for minutes or allocate gigabytes on a corrupt stream: docs/formats.md). Our own
    // bytes are: header, block framing, exact cells, evidence, provenance, and the Draco prefix
    // (magic, method, point count) that we check before Draco runs.
    const auto h = ReadHeader(b);
    ASSERT_TRUE(h.ok());
    std::vector<bool> draco_body(b.size(), false);
    if (p == Profile::kCompact) {
      size_t off = h->header_size;
      for (const auto& l : h->layers) {
        const size_t draco = b.find("DRACO", off);  // our framing before it, the checked prefix
        ASSERT_LT(draco, off + l.bytes);
        for (size_t k = draco + 15; k < off + l.bytes; ++k) draco_body[k] = true;
        off += l.bytes;
      }
    }
    size_t decoded_without_hash = 0, tried_without_hash = 0;
    for (size_t i = 0; i < b.size(); ++i) {
      std::string c = b;
      c[i] = static_cast<char>(c[i] ^ 0x5a);
      // With the hash: always an error (DATA_LOSS or INVALID_ARGUMENT), never a crash.
      auto r = DecodeTile(c);
      ASSERT_FALSE(r.ok()) << "byte " << i;
      EXPECT_TRUE(r.status().code() == StatusCode::kDataLoss || r.status().code() == StatusCode::kInvalidArgument);
      if (draco_body[i]) continue;
      // Without it: a clean error or a well-formed (different) tile; ASan/UBSan watch the rest.
      ++tried_without_hash;
      auto q = DecodeTile(c, no_hash);
      if (q.ok()) ++decoded_without_hash;
    }
    // Header and structure bytes are checked even without the hash.
    EXPECT_LT(decoded_without_hash, tried_without_hash) << ProfileName(p);
  }
}

TEST(TileCodec, HostileHeadersAreRejectedBeforeAllocating) {
  const std::string b = Encode(StreetTile(), Profile::kExact);
  auto h = ReadHeader(b);
  ASSERT_TRUE(h.ok());
  // Claim 2^31 cells in layer 0 (the count field follows the layer's resolution).
  std::string c = b;
  const size_t layer0 = 4 + 2 + 1 + 1 + 4 + 4 + 4 + 8 + 2 + h->map_id.size() + 1 + 8;
  const uint32_t huge = 1u << 31;
  std::memcpy(c.data() + layer0, &huge, 4);
  EXPECT_EQ(DecodeTile(c).status().code(), StatusCode::kInvalidArgument);
  DecodeOptions small;
  small.max_bytes = 1000;
  EXPECT_EQ(DecodeTile(b, small).status().code(), StatusCode::kInvalidArgument);
  EXPECT_FALSE(DecodeTile("HDMT").ok());
  EXPECT_FALSE(DecodeTile("").ok());
  EXPECT_FALSE(DecodeTile(std::string(1000, '\0')).ok());
  // A future format version is refused with a clear message.
  std::string v = b;
  v[4] = static_cast<char>(kFormatVersion + 1);
  auto r = DecodeTile(v);
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find("version"), std::string::npos);
}

// Every format version must stay readable forever: committed blobs (written once per version by
// HDMAP_WRITE_GOLDEN=1 tile_codec_test, which writes the current version's) decode to the
// deterministic StreetTile content.
TEST(TileCodec, GoldenBlobsOfEveryVersionStillDecode) {
  const Tile t = StreetTile(7);
  for (Profile p : {Profile::kExact, Profile::kCompact}) {
    if (std::getenv("HDMAP_WRITE_GOLDEN")) {
      const std::string v = "v" + std::to_string(kFormatVersion);
      std::ofstream(kCodecDir / "golden" / ("tile_" + v + "_" + ProfileName(p) + ".bin"), std::ios::binary)
          << Encode(t, p, "golden");
      // Fuzz seeds: a small tile in both profiles, an empty tile, a header alone.
      Tile small({0, 0}, {});
      core::Points pts = testing::StreetScene(3, 0.6);
      pts.erase(std::remove_if(pts.begin(), pts.end(), [](const Vec3& q) { return q.x() < 0 || q.y() < 0; }),
                pts.end());
      small.InsertPoints(pts, "job");
      (void)small.AddEvidence(core::VoxelKey(3, 4, 1), {2, 7, 99});
      const std::string seed = Encode(small, p, "seed");
      const std::string suffix = std::string(ProfileName(p)) + "_" + v;
      std::ofstream(kCodecDir / "corpus" / ("seed_small_" + suffix), std::ios::binary) << seed;
      std::ofstream(kCodecDir / "corpus" / ("seed_empty_" + suffix), std::ios::binary)
          << Encode(Tile({-3, 2}, {}), p, "");
      std::ofstream(kCodecDir / "corpus" / ("seed_header_" + suffix), std::ios::binary)
          << seed.substr(0, ReadHeader(seed)->header_size);
    }
    for (uint16_t version = kMinFormatVersion; version <= kFormatVersion; ++version) {
      const fs::path f = kCodecDir / "golden" / ("tile_v" + std::to_string(version) + "_" + ProfileName(p) + ".bin");
      std::ifstream in(f, std::ios::binary);
      ASSERT_TRUE(in) << f;
      const std::string b((std::istreambuf_iterator<char>(in)), {});
      auto d = DecodeTile(b);
      ASSERT_TRUE(d.ok()) << f << ": " << d.status().ToString();
      EXPECT_EQ(d->header.format_version, version);
      EXPECT_EQ(d->header.map_id, "golden");
      if (p == Profile::kExact) {
        EXPECT_TRUE(d->tile.Equals(t)) << f;
      } else {
        ExpectCompactAccuracy(t, d->tile);
      }
    }
  }
  // The current version's blobs are what the encoder writes today (the format is deterministic).
  for (Profile p : {Profile::kExact, Profile::kCompact}) {
    std::ifstream in(kCodecDir / "golden" / ("tile_v" + std::to_string(kFormatVersion) + "_" + ProfileName(p) + ".bin"),
                     std::ios::binary);
    const std::string b((std::istreambuf_iterator<char>(in)), {});
    EXPECT_EQ(b, Encode(t, p, "golden")) << ProfileName(p);
  }
}

TEST(TileCodec, FuzzCorpusReplays) {
  size_t n = 0;
  for (const auto& e : fs::directory_iterator(kCodecDir / "corpus")) {
    std::ifstream in(e.path(), std::ios::binary);
    const std::string b((std::istreambuf_iterator<char>(in)), {});
    LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(b.data()), b.size());
    ++n;
  }
  EXPECT_GE(n, 4u);
}

}  // namespace
}  // namespace hdmap::codec
