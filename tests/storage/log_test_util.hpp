// Helpers of the drive-log tests: valid test messages, file bytes, and an independent encoder /
// parser of the chunk layout written from docs/formats.md with zlib directly (not the library's
// own code), so the tests also check the documented format.
#pragma once

#include <zlib.h>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::testing {

inline void SetIdentity(hdmap::v1::Transform* t, double x = 0, double y = 0, double z = 0) {
  t->clear_m();
  const double m[16] = {1, 0, 0, x, 0, 1, 0, y, 0, 0, 1, z, 0, 0, 0, 1};
  for (double v : m) t->add_m(v);
}

inline constexpr int64_t kT0 = 1700000000LL * 1000000000LL;  // 2023-11-14T22:13:20Z

inline hdmap::v1::DriveLogHeader MakeHeader() {
  hdmap::v1::DriveLogHeader h;
  h.set_format_version(1);
  h.set_log_id("log-0001");
  h.set_vehicle_id("veh-7");
  h.set_map_id("map-a");
  h.set_start_time_ns(kT0);
  auto* s = h.add_sensors();
  s->set_id("lidar_top");
  s->set_model("sim-64");
  SetIdentity(s->mutable_t_vehicle_sensor(), 1.2, 0.0, 1.8);
  s->set_beams(64);
  s->set_rate_hz(10);
  auto* s2 = h.add_sensors();
  s2->set_id("lidar_rear");
  s2->set_model("sim-16");
  SetIdentity(s2->mutable_t_vehicle_sensor(), -1.0, 0.0, 1.5);
  SetIdentity(h.mutable_t_vehicle_gnss(), 0.3, 0.0, 1.9);
  h.set_lidar_gnss_time_offset_ns(1500);
  h.set_source("logio test");
  h.set_local_frame("test_world");
  return h;
}

// A frame that passes ValidateFrame with default limits; contents vary with `index` and `seed`.
// Every fourth frame omits the optional parts (odometry, time offsets, labels, pose).
inline hdmap::v1::DriveLogFrame MakeFrame(uint64_t index, size_t points, uint32_t seed = 1) {
  std::mt19937 rng(seed * 7919u + static_cast<uint32_t>(index));
  std::uniform_real_distribution<float> u(-50.f, 50.f);
  hdmap::v1::DriveLogFrame f;
  f.set_sensor_id(index % 3 == 2 ? "lidar_rear" : "lidar_top");
  f.set_timestamp_ns(kT0 + static_cast<int64_t>(index) * 100000000LL);
  f.set_index(index);
  auto* g = f.mutable_gnss();
  g->set_latitude_deg(48.1 + 1e-5 * index);
  g->set_longitude_deg(11.5 - 1e-5 * index);
  g->set_height_m(520.0 + 0.01 * index);
  const double cov[9] = {0.04, 0.001, 0, 0.001, 0.04, 0, 0, 0, 0.09};
  for (double c : cov) g->add_position_covariance(c);
  g->set_fix_type(hdmap::v1::GNSS_FIX_RTK_FIXED);
  auto* ins = f.mutable_ins();
  const double yaw = 0.01 * index;
  ins->set_qw(std::cos(yaw / 2));
  ins->set_qz(std::sin(yaw / 2));
  for (int i = 0; i < 9; ++i) ins->add_orientation_covariance(i % 4 == 0 ? 1e-4 : 0.0);
  const bool full = index % 4 != 3;
  if (full) {
    f.mutable_odometry()->set_speed_mps(10.0);
    f.mutable_odometry()->set_yaw_rate_rps(0.1);
    SetIdentity(f.mutable_t_local_vehicle(), static_cast<double>(index), 0.5, 0.0);
  }
  storage::LidarScan scan;
  for (size_t i = 0; i < points; ++i) {
    scan.xyz.emplace_back(u(rng), u(rng), u(rng) * 0.1f);
    scan.intensity.push_back(static_cast<float>(i % 256));
    if (full) {
      scan.time_offset.push_back(0.1f * static_cast<float>(i) / static_cast<float>(points));
      scan.label.push_back(static_cast<uint8_t>(i % 3));
    }
  }
  if (!storage::PackLidarScan(scan, f.mutable_points()).ok()) throw std::runtime_error("PackLidarScan failed");
  return f;
}

inline std::string ReadFileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

inline void WriteFileBytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error("cannot write " + path);
}

// --- The documented layout, encoded independently -------------------------------------------
inline uint32_t ZCrc(const std::string& s) {
  return static_cast<uint32_t>(crc32(0, reinterpret_cast<const Bytef*>(s.data()), static_cast<uInt>(s.size())));
}
inline std::string Le32(uint32_t v) {
  std::string s(4, '\0');
  for (int i = 0; i < 4; ++i) s[i] = static_cast<char>((v >> (8 * i)) & 0xff);
  return s;
}
inline std::string Le64(uint64_t v) { return Le32(static_cast<uint32_t>(v)) + Le32(static_cast<uint32_t>(v >> 32)); }
inline uint32_t FromLe32(const std::string& s, size_t at) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(s.at(at + i));
  return v;
}

inline std::string FileHeaderBytes(uint32_t version = 1) {
  std::string h = std::string("HDMAPLOG") + Le32(version);
  return h + Le32(ZCrc(h));
}
// A chunk with a correct header CRC and the given payload CRC (default: correct).
inline std::string ChunkBytes(uint32_t type, const std::string& payload, uint32_t declared_length,
                              bool good_payload_crc = true) {
  std::string h = Le32(declared_length) + Le32(type) + Le32(good_payload_crc ? ZCrc(payload) : ~ZCrc(payload));
  return h + Le32(ZCrc(h)) + payload;
}
inline std::string ChunkBytes(uint32_t type, const std::string& payload) {
  return ChunkBytes(type, payload, static_cast<uint32_t>(payload.size()));
}
inline std::string EndChunkBytes(uint64_t frames) { return ChunkBytes(3, Le64(frames)); }

struct ChunkSpan {
  uint64_t offset;  // of the 16-byte chunk header
  uint32_t length;  // payload bytes
  uint32_t type;
  uint64_t end() const { return offset + 16 + length; }
};

// Parses a well-formed log's layout, checking magic and every CRC (throws on a defect).
inline std::vector<ChunkSpan> ParseLayout(const std::string& bytes) {
  if (bytes.size() < 16 || bytes.compare(0, 8, "HDMAPLOG") != 0 || FromLe32(bytes, 8) != 1 ||
      FromLe32(bytes, 12) != ZCrc(bytes.substr(0, 12))) {
    throw std::runtime_error("bad file header");
  }
  std::vector<ChunkSpan> chunks;
  uint64_t at = 16;
  while (at < bytes.size()) {
    if (at + 16 > bytes.size()) throw std::runtime_error("truncated chunk header");
    if (FromLe32(bytes, at + 12) != ZCrc(bytes.substr(at, 12))) throw std::runtime_error("chunk header crc");
    ChunkSpan c{at, FromLe32(bytes, at), FromLe32(bytes, at + 4)};
    if (c.end() > bytes.size()) throw std::runtime_error("truncated payload");
    if (FromLe32(bytes, at + 8) != ZCrc(bytes.substr(at + 16, c.length))) throw std::runtime_error("payload crc");
    chunks.push_back(c);
    at = c.end();
  }
  return chunks;
}

}  // namespace hdmap::testing
