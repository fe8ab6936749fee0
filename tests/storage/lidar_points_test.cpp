// PackLidarScan / UnpackLidarScan: byte layout, exact round trip, size validation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "hdmap/storage/log/lidar_points.hpp"

namespace hdmap::storage {
namespace {

TEST(LidarPoints, LayoutIsFloat32LittleEndianXyzi) {
  LidarScan scan;
  scan.xyz = {Eigen::Vector3f(1.0f, -2.0f, 0.5f)};
  scan.intensity = {255.0f};
  scan.time_offset = {0.25f};
  scan.label = {2};
  scan.ring = {0x0102};
  hdmap::v1::LidarPoints p;
  ASSERT_TRUE(PackLidarScan(scan, &p).ok());
  EXPECT_EQ(p.rings(), std::string("\x02\x01", 2));  // uint16 little-endian
  // IEEE-754 binary32, little-endian: 1.0 = 3f800000, -2.0 = c0000000, 0.5 = 3f000000,
  // 255.0 = 437f0000, 0.25 = 3e800000.
  const std::string xyzi("\x00\x00\x80\x3f\x00\x00\x00\xc0\x00\x00\x00\x3f\x00\x00\x7f\x43", 16);
  EXPECT_EQ(p.xyzi(), xyzi);
  EXPECT_EQ(p.time_offsets(), std::string("\x00\x00\x80\x3e", 4));
  EXPECT_EQ(p.labels(), std::string("\x02", 1));
}

TEST(LidarPoints, RoundTripIsExact) {
  LidarScan scan;
  const float specials[] = {0.0f, -0.0f, std::numeric_limits<float>::denorm_min(), 1e-30f, 123456.789f, -3.5f};
  for (int i = 0; i < 1000; ++i) {
    const float s = specials[i % 6];
    scan.xyz.emplace_back(s * static_cast<float>(i), static_cast<float>(i) * 0.001f, -s);
    scan.intensity.push_back(static_cast<float>(i % 97));
    scan.time_offset.push_back(static_cast<float>(i) * 1e-4f);
    scan.label.push_back(static_cast<uint8_t>(i % 256));
    scan.ring.push_back(static_cast<uint16_t>(i * 67));
  }
  hdmap::v1::LidarPoints p;
  ASSERT_TRUE(PackLidarScan(scan, &p).ok());
  EXPECT_EQ(p.xyzi().size(), 16000u);
  EXPECT_EQ(*LidarPointCount(p), 1000u);
  auto back = UnpackLidarScan(p);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->size(), scan.size());
  for (size_t i = 0; i < scan.size(); ++i) {
    for (int k = 0; k < 3; ++k) {  // bitwise: -0.0 and denormals survive
      EXPECT_EQ(std::memcmp(&back->xyz[i][k], &scan.xyz[i][k], 4), 0) << i << "," << k;
    }
  }
  EXPECT_EQ(back->intensity, scan.intensity);
  EXPECT_EQ(back->time_offset, scan.time_offset);
  EXPECT_EQ(back->label, scan.label);
  EXPECT_EQ(back->ring, scan.ring);
}

TEST(LidarPoints, OptionalFieldsMayBeEmpty) {
  LidarScan scan;
  scan.xyz = {Eigen::Vector3f(1, 2, 3), Eigen::Vector3f(4, 5, 6)};
  hdmap::v1::LidarPoints p;
  p.set_labels("stale");  // replaced contents
  ASSERT_TRUE(PackLidarScan(scan, &p).ok());
  EXPECT_TRUE(p.time_offsets().empty());
  EXPECT_TRUE(p.labels().empty());
  // Unpacking into a scan with stale data resizes every vector.
  LidarScan out;
  out.xyz.resize(10);
  out.time_offset.resize(10, 1.0f);
  out.label.resize(10, 9);
  out.ring.resize(10, 7);
  ASSERT_TRUE(UnpackLidarScan(p, &out).ok());
  EXPECT_TRUE(out.ring.empty());
  ASSERT_EQ(out.xyz.size(), 2u);
  EXPECT_EQ(out.xyz[1], Eigen::Vector3f(4, 5, 6));
  EXPECT_EQ(out.intensity, (std::vector<float>{0.0f, 0.0f}));  // no intensity packs as 0
  EXPECT_TRUE(out.time_offset.empty());
  EXPECT_TRUE(out.label.empty());

  LidarScan empty;
  hdmap::v1::LidarPoints pe;
  ASSERT_TRUE(PackLidarScan(empty, &pe).ok());
  EXPECT_EQ(*LidarPointCount(pe), 0u);
  EXPECT_EQ(UnpackLidarScan(pe)->size(), 0u);
}

TEST(LidarPoints, PackRejectsMismatchedSizes) {
  LidarScan scan;
  scan.xyz = {Eigen::Vector3f(1, 2, 3), Eigen::Vector3f(4, 5, 6)};
  hdmap::v1::LidarPoints p;
  scan.intensity = {1.0f};
  Status s = PackLidarScan(scan, &p);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("LidarScan.intensity has 1 entries for 2 points"), std::string::npos) << s.message();
  scan.intensity.clear();
  scan.time_offset = {0.1f, 0.2f, 0.3f};
  EXPECT_EQ(PackLidarScan(scan, &p).code(), StatusCode::kInvalidArgument);
  scan.time_offset.clear();
  scan.label = {1};
  s = PackLidarScan(scan, &p);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("LidarScan.label"), std::string::npos);
  scan.label.clear();
  scan.ring = {1, 2, 3};
  s = PackLidarScan(scan, &p);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("LidarScan.ring has 3 entries"), std::string::npos) << s.message();
}

TEST(LidarPoints, UnpackRejectsInconsistentPayloads) {
  hdmap::v1::LidarPoints p;
  p.set_xyzi(std::string(17, '\0'));
  auto r = UnpackLidarScan(p);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("xyzi has 17 bytes, not a multiple of 16"), std::string::npos);
  p.set_xyzi(std::string(32, '\0'));
  p.set_time_offsets(std::string(4, '\0'));
  r = UnpackLidarScan(p);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("time_offsets has 4 bytes for 2 points"), std::string::npos);
  p.clear_time_offsets();
  p.set_labels(std::string(3, '\1'));
  r = UnpackLidarScan(p);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("labels has 3 bytes for 2 points"), std::string::npos);
  p.set_labels(std::string(2, '\1'));
  p.set_rings(std::string(3, '\0'));
  r = UnpackLidarScan(p);
  EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(r.status().message().find("rings has 3 bytes for 2 points"), std::string::npos);
  p.clear_rings();
  ASSERT_TRUE(UnpackLidarScan(p).ok());
  EXPECT_EQ(UnpackLidarScan(p)->label, (std::vector<uint8_t>{1, 1}));
}

}  // namespace
}  // namespace hdmap::storage
