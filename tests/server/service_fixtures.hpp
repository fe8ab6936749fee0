// Fixtures of the server tests: a tokens file with one token per role, real tile blobs built
// with the codec, real drive logs written with storage/log's LogWriter, and a server on
// 127.0.0.1:0 over the real embedded store in a temp dir.
#pragma once

#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "hdmap/client/map_client.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/tile/tile.hpp"
#include "hdmap/server/auth.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/storage/log/log_writer.hpp"
#include "hdmap/storage/stores.hpp"
#include "storage/log_test_util.hpp"
#include "testing/temp_dir.hpp"

namespace hdmap::testing {

// Tokens (the plain secrets; the file holds only their SHA-256).
inline const std::string kVehicleToken = "vehicle-secret-veh-7";
inline const std::string kVehicle2Token = "vehicle-secret-veh-9";
inline const std::string kEngineerToken = "engineer-secret";
inline const std::string kReaderToken = "reader-secret";
inline const std::string kAdminToken = "admin-secret";

inline std::string TokensYaml() {
  using server::Sha256Hex;
  return "tokens:\n"
         "  - {name: veh-7-uploader, role: vehicle, vehicle_id: veh-7, sha256: " +
         Sha256Hex(kVehicleToken) +
         "}\n"
         "  - {name: veh-9-uploader, role: vehicle, vehicle_id: veh-9, sha256: " +
         Sha256Hex(kVehicle2Token) +
         "}\n"
         "  - {name: alice, role: engineer, sha256: " +
         Sha256Hex(kEngineerToken) +
         "}\n"
         "  - {name: viewer, role: reader, sha256: " +
         Sha256Hex(kReaderToken) +
         "}\n"
         "  - {name: root, role: admin, sha256: " +
         Sha256Hex(kAdminToken) + "}\n";
}

inline std::string WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  return path;
}

inline server::ServerConfig TestConfig(const std::string& dir) {
  server::ServerConfig c;
  c.listen_address = "127.0.0.1:0";
  c.storage.root = dir + "/store";
  c.auth.tokens_file = WriteText(dir + "/tokens.yaml", TokensYaml());
  c.worker_threads = 4;
  c.watch.poll_interval_ms = 20;
  c.log_level = "warn";
  c.shutdown_grace_ms = 2000;
  c.workers.threads = 0;  // the API tests lease and finish jobs themselves (workers: tests/workers)
  return c;
}

inline std::unique_ptr<client::MapClient> ClientAs(int port, const std::string& token, int deadline_ms = 10000) {
  client::ClientConfig cc;
  cc.token = token;
  cc.deadline_ms = deadline_ms;
  return client::MapClient::Connect("127.0.0.1:" + std::to_string(port), cc);
}

/// CreateMap request for a LocalCartesianUTM map in Tokyo with 32 m tiles, 2 m + 1 m layers.
inline hdmap::v1::CreateMapRequest MapRequest(const std::string& map_id) {
  hdmap::v1::CreateMapRequest r;
  r.set_map_id(map_id);
  auto* p = r.mutable_projection();
  p->set_projector_type(hdmap::v1::PROJECTOR_LOCAL_CARTESIAN_UTM);
  p->set_origin_latitude_deg(35.6812);
  p->set_origin_longitude_deg(139.7671);
  r.mutable_tile_layout()->set_tile_size_m(32);
  r.mutable_tile_layout()->add_ndt_resolutions_m(2.0);
  r.mutable_tile_layout()->add_ndt_resolutions_m(1.0);
  r.mutable_tile_layout()->set_evidence_resolution_m(0.5);
  r.mutable_settings()->set_review_policy(hdmap::v1::REVIEW_POLICY_REVIEW);
  r.mutable_settings()->set_confirmations_k(1);
  return r;
}

inline core::TileConfig MapTileConfig() {
  core::TileConfig c;
  c.tile_size = 32;
  c.ndt_resolutions = {2.0, 1.0};
  c.evidence_resolution = 0.5;
  return c;
}

/// A real tile: a ground plane and a wall inside tile `key`, `points` points, seeded.
inline core::Tile MakeTile(core::TileKey key, uint32_t seed, size_t points = 4000, const std::string& job = "base") {
  const core::TileConfig cfg = MapTileConfig();
  core::Tile tile(key, cfg);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.05, cfg.tile_size - 0.05);
  std::normal_distribution<double> n(0.0, 0.02);
  core::Points pts;
  for (size_t i = 0; i < points; ++i) {
    const double x = key.ix * cfg.tile_size + u(rng), y = key.iy * cfg.tile_size + u(rng);
    if (i % 3 == 0) {
      pts.emplace_back(key.ix * cfg.tile_size + 10.0 + n(rng), y, 0.2 + std::fmod(u(rng), 3.0));  // a wall
    } else {
      pts.emplace_back(x, y, n(rng));  // the ground
    }
  }
  tile.InsertPoints(pts, job);
  return tile;
}

inline std::string ExactBlob(const core::Tile& tile, const std::string& map_id) {
  codec::EncodeOptions o;
  o.profile = codec::Profile::kExact;
  o.map_id = map_id;
  auto r = codec::EncodeTile(tile, o);
  if (!r.ok()) throw std::runtime_error(r.status().ToString());
  return *r;
}

inline storage::TileWrite TileWriteOf(const core::Tile& tile, const std::string& map_id) {
  storage::TileWrite w;
  w.key = tile.key();
  w.exact_blob = ExactBlob(tile, map_id);
  codec::EncodeOptions o;
  o.profile = codec::Profile::kCompact;
  o.map_id = map_id;
  w.compact_blob = *codec::EncodeTile(tile, o);
  return w;
}

/// Writes a drive log (MakeHeader / MakeFrame of the logio tests) and returns its size.
inline uint64_t WriteDriveLog(const std::string& path, const hdmap::v1::DriveLogHeader& header, size_t frames,
                              size_t points, uint32_t seed = 1,
                              const std::function<void(hdmap::v1::DriveLogFrame&)>& tweak = nullptr) {
  auto w = storage::LogWriter::Open(path);
  if (!w.ok()) throw std::runtime_error(w.status().ToString());
  if (!(*w)->WriteHeader(header).ok()) throw std::runtime_error("WriteHeader");
  for (size_t i = 0; i < frames; ++i) {
    auto f = MakeFrame(i, points, seed);
    if (tweak) tweak(f);
    if (!(*w)->WriteFrame(f).ok()) throw std::runtime_error("WriteFrame");
  }
  if (!(*w)->Close().ok()) throw std::runtime_error("Close");
  return std::ifstream(path, std::ios::binary | std::ios::ate).tellg();
}

inline hdmap::v1::DriveLogHeader LogHeader(const std::string& log_id, const std::string& vehicle,
                                           const std::string& map_id) {
  auto h = MakeHeader();
  h.set_log_id(log_id);
  h.set_vehicle_id(vehicle);
  h.set_map_id(map_id);
  return h;
}

}  // namespace hdmap::testing
