// Proves the dependency stack links and works for real: OpenVDB, Draco, GeographicLib, gRPC, PCL.
#include <gtest/gtest.h>

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/point_cloud/point_cloud_builder.h>
#include <openvdb/openvdb.h>
#include <pcl/io/pcd_io.h>
#include <pcl/point_types.h>
#include <GeographicLib/MGRS.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include <filesystem>
#include <sstream>

#include "hdmap/client/map_client.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/version.hpp"
#include "testing/temp_dir.hpp"

TEST(StackSmoke, OpenVdbGridWriteReadThroughAccessor) {
  openvdb::initialize();
  auto grid = openvdb::FloatGrid::create(0.0f);
  grid->setName("density");
  {
    auto acc = grid->getAccessor();
    for (int i = 0; i < 100; ++i) acc.setValue(openvdb::Coord(i, -i, 2 * i), static_cast<float>(i) + 0.5f);
  }
  hdmap::testing::TempDir dir;
  const std::string path = dir.path() + "/g.vdb";
  {
    openvdb::io::File f(path);
    f.write({grid});
    f.close();
  }
  openvdb::io::File f(path);
  f.open();
  auto base = f.readGrid("density");
  f.close();
  auto back = openvdb::gridPtrCast<openvdb::FloatGrid>(base);
  ASSERT_TRUE(back);
  EXPECT_EQ(back->activeVoxelCount(), 100u);
  auto acc = back->getConstAccessor();
  for (int i = 0; i < 100; ++i) EXPECT_FLOAT_EQ(acc.getValue(openvdb::Coord(i, -i, 2 * i)), i + 0.5f);
  EXPECT_FLOAT_EQ(acc.getValue(openvdb::Coord(1, 1, 1)), 0.0f);
}

TEST(StackSmoke, DracoSixComponentAttributeRoundTrip) {
  constexpr int kN = 500;
  draco::PointCloudBuilder b;
  b.Start(kN);
  const int pos = b.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  const int gen = b.AddAttribute(draco::GeometryAttribute::GENERIC, 6, draco::DT_FLOAT32);
  std::vector<float> p(3 * kN), g(6 * kN);
  for (int i = 0; i < kN; ++i) {
    for (int k = 0; k < 3; ++k) p[3 * i + k] = 0.01f * static_cast<float>(i * (k + 1));
    for (int k = 0; k < 6; ++k) g[6 * i + k] = static_cast<float>(i) * 0.1f + static_cast<float>(k);
    b.SetAttributeValueForPoint(pos, draco::PointIndex(i), &p[3 * i]);
    b.SetAttributeValueForPoint(gen, draco::PointIndex(i), &g[6 * i]);
  }
  auto pc = b.Finalize(false);
  ASSERT_TRUE(pc);
  draco::Encoder enc;
  enc.SetEncodingMethod(draco::POINT_CLOUD_SEQUENTIAL_ENCODING);
  draco::EncoderBuffer buf;
  ASSERT_TRUE(enc.EncodePointCloudToBuffer(*pc, &buf).ok());
  draco::DecoderBuffer in;
  in.Init(buf.data(), buf.size());
  draco::Decoder dec;
  auto decoded = dec.DecodePointCloudFromBuffer(&in);
  ASSERT_TRUE(decoded.ok()) << decoded.status().error_msg_string();
  auto out = std::move(decoded).value();
  ASSERT_EQ(out->num_points(), static_cast<uint32_t>(kN));
  const auto* ga = out->GetNamedAttribute(draco::GeometryAttribute::GENERIC);
  ASSERT_NE(ga, nullptr);
  ASSERT_EQ(ga->num_components(), 6);
  for (int i = 0; i < kN; ++i) {
    float v[6];
    ga->GetMappedValue(draco::PointIndex(i), v);
    for (int k = 0; k < 6; ++k) EXPECT_EQ(v[k], g[6 * i + k]);  // sequential, unquantized: exact
  }
}

TEST(StackSmoke, GeographicLibUtmRoundTrip) {
  // GeoConvert's documented example: MGRS 38SMB4488 (1 km precision) is the cell centred at
  // UTM 38n 444500 3688500.
  int zone = 0, prec = 0;
  bool north = false;
  double x = 0, y = 0;
  GeographicLib::MGRS::Reverse("38SMB4488", zone, north, x, y, prec, true);
  EXPECT_EQ(zone, 38);
  EXPECT_TRUE(north);
  EXPECT_DOUBLE_EQ(x, 444500.0);
  EXPECT_DOUBLE_EQ(y, 3688500.0);
  // UTM -> WGS84 -> UTM round trip below a millimetre.
  double lat = 0, lon = 0;
  GeographicLib::UTMUPS::Reverse(zone, north, x, y, lat, lon);
  EXPECT_NEAR(lat, 33.33, 0.01);
  EXPECT_NEAR(lon, 44.41, 0.01);
  int zone2 = 0;
  bool north2 = false;
  double x2 = 0, y2 = 0;
  GeographicLib::UTMUPS::Forward(lat, lon, zone2, north2, x2, y2);
  EXPECT_EQ(zone2, zone);
  EXPECT_NEAR(x2, x, 1e-3);
  EXPECT_NEAR(y2, y, 1e-3);
}

TEST(StackSmoke, GrpcUnaryCallOnLoopback) {
  hdmap::server::ServerConfig cfg;
  cfg.listen_address = "127.0.0.1:0";
  auto server = hdmap::server::MapServer::Start(cfg);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  ASSERT_GT((*server)->port(), 0);
  auto client = hdmap::client::MapClient::Connect("127.0.0.1:" + std::to_string((*server)->port()));
  auto info = client->GetServerInfo();
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_EQ(info->version, hdmap::kVersion);
  EXPECT_GT(info->start_time_ns, 0);
  (*server)->Shutdown();
  // With the server gone the client reports UNAVAILABLE instead of crashing.
  hdmap::client::ClientConfig cc;
  cc.deadline_ms = 500;
  auto gone = hdmap::client::MapClient::Connect("127.0.0.1:" + std::to_string((*server)->port()), cc);
  EXPECT_EQ(gone->GetServerInfo().status().code(), hdmap::StatusCode::kUnavailable);
}

TEST(StackSmoke, PclPcdWriteRead) {
  pcl::PointCloud<pcl::PointXYZI> cloud;
  for (int i = 0; i < 1000; ++i) {
    pcl::PointXYZI p;
    p.x = 0.1f * i;
    p.y = -0.2f * i;
    p.z = 1.0f;
    p.intensity = static_cast<float>(i % 256);
    cloud.push_back(p);
  }
  hdmap::testing::TempDir dir;
  const std::string path = dir.path() + "/c.pcd";
  ASSERT_EQ(pcl::io::savePCDFileBinaryCompressed(path, cloud), 0);
  pcl::PointCloud<pcl::PointXYZI> back;
  ASSERT_EQ(pcl::io::loadPCDFile(path, back), 0);
  ASSERT_EQ(back.size(), cloud.size());
  for (size_t i = 0; i < cloud.size(); ++i) {
    EXPECT_EQ(back[i].x, cloud[i].x);
    EXPECT_EQ(back[i].intensity, cloud[i].intensity);
  }
}
