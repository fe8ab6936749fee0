#include "hdmap/codec/tile_codec.hpp"

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/compression/expert_encode.h>
#include <draco/point_cloud/point_cloud_builder.h>
#include <xxhash.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <tuple>

#include <Eigen/Eigenvalues>

namespace hdmap::codec {
namespace {

using core::Mat3;
using core::Vec3;
using core::VoxelKey;

constexpr char kMagic[4] = {'H', 'D', 'M', 'T'};
constexpr size_t kMaxMapId = 255;
constexpr size_t kMaxLayers = 8;
constexpr size_t kExactCellBytes = 12 + 8 + 9 * 8;     // key, count, sum[3], sum_sq[6]
constexpr size_t kEvidenceBytes = 12 + 4 + 4 + 8;      // key, hits, misses, last_observed_ns
// Draco attribute unique ids in a compact layer.
enum : uint32_t { kAttOffset = 1, kAttLogEig = 2, kAttRot = 3, kAttCount = 4, kAttLogEigMinor = 5 };
// Keys: sorted, as varint deltas of a linear index, deflated (zlib). Bounded: one key needs at
// most 10 varint bytes.
constexpr size_t kMaxVarintBytes = 10;

// ---- little-endian writer / bounds-checked reader ----
class Writer {
 public:
  template <typename T>
  void Put(T v) {
    static_assert(std::is_trivially_copyable_v<T>);
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    out_.append(b, sizeof(T));
  }
  void PutBytes(std::string_view s) { out_.append(s.data(), s.size()); }
  std::string& str() { return out_; }

 private:
  std::string out_;
};

class Reader {
 public:
  explicit Reader(std::string_view b) : b_(b) {}
  template <typename T>
  bool Get(T* v) {
    if (b_.size() - pos_ < sizeof(T)) return false;
    std::memcpy(v, b_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool GetBytes(size_t n, std::string_view* out) {
    if (b_.size() - pos_ < n) return false;
    *out = b_.substr(pos_, n);
    pos_ += n;
    return true;
  }
  size_t pos() const { return pos_; }
  size_t remaining() const { return b_.size() - pos_; }

 private:
  std::string_view b_;
  size_t pos_ = 0;
};

uint64_t Hash64(std::string_view s) { return XXH3_64bits(s.data(), s.size()); }

// The integrity hash covers every byte of the blob except the hash field itself (the last 8
// bytes of the header): header fields are protected too, not only the payload.
uint64_t BlobHash(std::string_view blob, size_t header_size) {
  XXH3_state_t* st = XXH3_createState();
  XXH3_64bits_reset(st);
  XXH3_64bits_update(st, blob.data(), header_size - 8);
  XXH3_64bits_update(st, blob.data() + header_size, blob.size() - header_size);
  const uint64_t h = XXH3_64bits_digest(st);
  XXH3_freeState(st);
  return h;
}

bool FiniteAll(const double* v, int n) {
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}

// ---- exact blocks ----
std::string EncodeExactLayer(const std::vector<core::KeyedStats>& cells) {
  Writer w;
  for (const auto& c : cells) {
    w.Put<int32_t>(c.key.x());
    w.Put<int32_t>(c.key.y());
    w.Put<int32_t>(c.key.z());
    w.Put<uint64_t>(c.stats.count);
    for (double v : c.stats.sum) w.Put<double>(v);
    for (double v : c.stats.sum_sq) w.Put<double>(v);
  }
  return std::move(w.str());
}

std::string EncodeEvidence(const std::vector<core::KeyedEvidence>& cells) {
  Writer w;
  for (const auto& c : cells) {
    w.Put<int32_t>(c.key.x());
    w.Put<int32_t>(c.key.y());
    w.Put<int32_t>(c.key.z());
    w.Put<uint32_t>(c.cell.hits);
    w.Put<uint32_t>(c.cell.misses);
    w.Put<int64_t>(c.cell.last_observed_ns);
  }
  return std::move(w.str());
}

std::string EncodeProvenance(const std::map<std::string, uint64_t>& p) {
  Writer w;
  for (const auto& [job, n] : p) {
    w.Put<uint16_t>(static_cast<uint16_t>(job.size()));
    w.PutBytes(job);
    w.Put<uint64_t>(n);
  }
  return std::move(w.str());
}

// ---- compact layer (Draco) ----
struct CompactCell {
  VoxelKey key;
  float offset[3];
  float log_eig[3];
  float rot[3];
  uint32_t count;
};

// Covariance -> (log-eigenvalues, quaternion xyz with the largest |w| among the eigenvector
// sign choices, so w ≥ 1/2 and is recovered as sqrt(1 - x² - y² - z²)).
void Parametrize(const Mat3& cov, double floor_ratio, float log_eig[3], float rot[3]) {
  Eigen::SelfAdjointEigenSolver<Mat3> es(cov);
  Vec3 ev = es.eigenvalues();  // ascending
  Mat3 V = es.eigenvectors();
  if (V.determinant() < 0) V.col(0) = -V.col(0);
  const double mx = std::max(ev.maxCoeff(), 1e-12);
  for (int i = 0; i < 3; ++i) log_eig[i] = static_cast<float>(std::log(std::max(ev[i], floor_ratio * mx)));
  Eigen::Quaterniond q(V);
  q.normalize();
  // The four rotations V·diag(±1,±1,±1) with det +1 are q, q·x̂, q·ŷ, q·ẑ (times ±1).
  const Eigen::Quaterniond cands[4] = {q, q * Eigen::Quaterniond(0, 1, 0, 0), q * Eigen::Quaterniond(0, 0, 1, 0),
                                       q * Eigen::Quaterniond(0, 0, 0, 1)};
  Eigen::Quaterniond best = cands[0];
  for (const auto& c : cands)
    if (std::abs(c.w()) > std::abs(best.w())) best = c;
  if (best.w() < 0) best.coeffs() = -best.coeffs();
  rot[0] = static_cast<float>(best.x());
  rot[1] = static_cast<float>(best.y());
  rot[2] = static_cast<float>(best.z());
}

Mat3 Unparametrize(const float log_eig[3], const float rot[3]) {
  const double x = rot[0], y = rot[1], z = rot[2];
  const double w = std::sqrt(std::max(0.0, 1.0 - x * x - y * y - z * z));
  Eigen::Quaterniond q(w, x, y, z);
  q.normalize();
  const Mat3 V = q.toRotationMatrix();
  const Vec3 ev(std::exp(double(log_eig[0])), std::exp(double(log_eig[1])), std::exp(double(log_eig[2])));
  return V * ev.asDiagonal() * V.transpose();
}

Result<std::string> EncodeCompactLayer(const std::vector<core::KeyedStats>& cells, double res, const core::TileKey& tk,
                                       double tile_size, const CompactConfig& cfg, uint32_t* n_out) {
  std::vector<CompactCell> cc;
  int32_t zmin = std::numeric_limits<int32_t>::max();
  const int32_t bx = static_cast<int32_t>(std::llround(tk.ix * tile_size / res));
  const int32_t by = static_cast<int32_t>(std::llround(tk.iy * tile_size / res));
  for (const auto& c : cells) {
    if (c.stats.count < cfg.min_count) continue;
    CompactCell x;
    x.key = c.key;
    const Vec3 m = c.stats.Mean();
    for (int i = 0; i < 3; ++i) x.offset[i] = static_cast<float>(m[i] / res);  // in voxel units, [-0.5, 0.5]
    Parametrize(c.stats.Covariance(), cfg.eigen_floor_ratio, x.log_eig, x.rot);
    x.count = static_cast<uint32_t>(std::min<uint64_t>(c.stats.count, std::numeric_limits<uint32_t>::max()));
    zmin = std::min(zmin, c.key.z());
    cc.push_back(x);
  }
  *n_out = static_cast<uint32_t>(cc.size());
  Writer w;
  if (cc.empty()) {
    w.Put<int32_t>(0);
    return std::move(w.str());
  }
  // Keys: cells are sorted by key (x, y, z); linear index L = ((x - bx)·NY + (y - by))·NZ + (z - zmin)
  // increases, so the deltas are small varints that deflate well.
  int32_t zmax = zmin;
  for (const auto& c : cc) zmax = std::max(zmax, c.key.z());
  const uint64_t ny = static_cast<uint64_t>(std::llround(tile_size / res));
  const uint64_t nz = static_cast<uint64_t>(int64_t(zmax) - zmin + 1);
  std::string varints;
  uint64_t prev = 0;
  for (size_t i = 0; i < cc.size(); ++i) {
    const uint64_t L = (uint64_t(cc[i].key.x() - bx) * ny + uint64_t(cc[i].key.y() - by)) * nz +
                       uint64_t(cc[i].key.z() - zmin);
    uint64_t d = i == 0 ? L : L - prev;
    prev = L;
    while (d >= 0x80) {
      varints.push_back(static_cast<char>((d & 0x7f) | 0x80));
      d >>= 7;
    }
    varints.push_back(static_cast<char>(d));
  }
  uLongf zlen = compressBound(static_cast<uLong>(varints.size()));
  std::string z(zlen, '\0');
  if (compress2(reinterpret_cast<Bytef*>(z.data()), &zlen, reinterpret_cast<const Bytef*>(varints.data()),
                static_cast<uLong>(varints.size()), 9) != Z_OK) {
    return Status::Internal("zlib: cannot compress keys");
  }
  z.resize(zlen);
  w.Put<int32_t>(zmin);
  w.Put<uint32_t>(static_cast<uint32_t>(nz));
  w.Put<uint32_t>(static_cast<uint32_t>(z.size()));
  w.PutBytes(z);
  draco::PointCloudBuilder b;
  b.Start(static_cast<draco::PointIndex::ValueType>(cc.size()));
  const int a_pad = b.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_UINT8);  // id 0: unused
  const int a_off = b.AddAttribute(draco::GeometryAttribute::GENERIC, 3, draco::DT_FLOAT32);
  const int a_eig = b.AddAttribute(draco::GeometryAttribute::GENERIC, 2, draco::DT_FLOAT32);
  const int a_rot = b.AddAttribute(draco::GeometryAttribute::GENERIC, 3, draco::DT_FLOAT32);
  const int a_cnt = b.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_UINT8);
  const int a_min = b.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_FLOAT32);
  const uint8_t zero = 0;
  for (size_t i = 0; i < cc.size(); ++i) {
    const draco::PointIndex pi(static_cast<uint32_t>(i));
    b.SetAttributeValueForPoint(a_pad, pi, &zero);
    b.SetAttributeValueForPoint(a_off, pi, cc[i].offset);
    b.SetAttributeValueForPoint(a_eig, pi, &cc[i].log_eig[1]);  // the two largest (ascending order)
    b.SetAttributeValueForPoint(a_min, pi, &cc[i].log_eig[0]);  // the smallest, coarser
    b.SetAttributeValueForPoint(a_rot, pi, cc[i].rot);
    // Counts travel as quarter-octaves, round(4·log2 n): clients need a weight, not the exact n.
    const uint8_t q = static_cast<uint8_t>(std::lround(4.0 * std::log2(static_cast<double>(cc[i].count))));
    b.SetAttributeValueForPoint(a_cnt, pi, &q);
  }
  std::unique_ptr<draco::PointCloud> pc = b.Finalize(false);
  if (!pc) return Status::Internal("draco: cannot build the point cloud");
  for (int a : {a_pad, a_off, a_eig, a_rot, a_cnt, a_min}) pc->attribute(a)->set_unique_id(static_cast<uint32_t>(a));
  // Per-attribute quantization needs the expert encoder (draco::Encoder sets one per type).
  draco::ExpertEncoder ex(*pc);
  // Sequential: keeps the sorted order (decoding needs no reordering) and delta-predicts each
  // attribute along it; measured smaller and faster than the kd-tree here (docs/benchmarks.md).
  ex.SetEncodingMethod(draco::POINT_CLOUD_SEQUENTIAL_ENCODING);
  ex.SetSpeedOptions(cfg.draco_speed, cfg.draco_speed);
  // Offsets are in voxel units (range ≤ 1): enough bits for position_step_m at this resolution.
  const int off_bits = std::clamp(static_cast<int>(std::ceil(std::log2(res / cfg.position_step_m))), 4, 24);
  ex.SetAttributeQuantization(a_off, off_bits);
  ex.SetAttributeQuantization(a_eig, cfg.log_eigen_bits);
  ex.SetAttributeQuantization(a_min, cfg.log_eigen_minor_bits);
  ex.SetAttributeQuantization(a_rot, cfg.rotation_bits);
  draco::EncoderBuffer buf;
  const draco::Status st = ex.EncodeToBuffer(&buf);
  if (!st.ok()) return Status::Internal(std::string("draco encode: ") + st.error_msg());
  w.PutBytes(std::string_view(buf.data(), buf.size()));
  return std::move(w.str());
}

// Draco trusts its stream: check what we wrote before it sees a byte. Our encoder always emits
// "DRACO", bitstream 2.x, a point cloud (type 0), sequential (method 0), no flags, then the point
// count as int32; the count must equal the header's, so a corrupt count cannot make Draco
// allocate for billions of points. (The attribute streams after it are covered by the hash.)
Status CheckDracoPrefix(std::string_view d, uint32_t expected) {
  if (d.size() < 15 || d.substr(0, 5) != "DRACO" || d[5] != 2 || d[7] != 0 || d[8] != 0 || d[9] != 0 || d[10] != 0) {
    return Status::DataLoss("compact layer: not a Draco sequential point cloud of the expected form");
  }
  int32_t n = 0;
  std::memcpy(&n, d.data() + 11, 4);
  if (n < 0 || static_cast<uint32_t>(n) != expected) {
    return Status::DataLoss("compact layer: Draco point count " + std::to_string(n) + " differs from the header's " +
                            std::to_string(expected));
  }
  return Status::Ok();
}

Status DecodeCompactLayer(std::string_view block, size_t layer, double res, uint32_t expected, core::Tile* tile) {
  Reader r(block);
  int32_t zmin = 0;
  if (!r.Get(&zmin)) return Status::DataLoss("compact layer: truncated");
  if (expected == 0) {
    if (r.remaining() != 0) return Status::DataLoss("compact layer: bytes after an empty layer");
    return Status::Ok();
  }
  uint32_t nz = 0, zbytes = 0;
  std::string_view zkeys;
  if (!r.Get(&nz) || !r.Get(&zbytes) || !r.GetBytes(zbytes, &zkeys) || nz == 0 || nz > (1u << 24)) {
    return Status::DataLoss("compact layer: truncated or invalid key block");
  }
  std::string varints(size_t(expected) * kMaxVarintBytes, '\0');
  uLongf vlen = static_cast<uLongf>(varints.size());
  if (uncompress(reinterpret_cast<Bytef*>(varints.data()), &vlen, reinterpret_cast<const Bytef*>(zkeys.data()),
                 static_cast<uLong>(zkeys.size())) != Z_OK) {
    return Status::DataLoss("compact layer: corrupt key block");
  }
  varints.resize(vlen);
  const uint64_t ny = static_cast<uint64_t>(std::llround(tile->config().tile_size / res));
  std::vector<VoxelKey> keys;
  keys.reserve(expected);
  {
    const core::TileKey tk0 = tile->key();
    const int64_t bx0 = std::llround(tk0.ix * tile->config().tile_size / res);
    const int64_t by0 = std::llround(tk0.iy * tile->config().tile_size / res);
    size_t p = 0;
    uint64_t L = 0;
    for (uint32_t i = 0; i < expected; ++i) {
      uint64_t d = 0;
      int shift = 0;
      for (;;) {
        if (p >= varints.size() || shift > 63) return Status::DataLoss("compact layer: truncated key stream");
        const uint8_t byte = static_cast<uint8_t>(varints[p++]);
        d |= uint64_t(byte & 0x7f) << shift;
        shift += 7;
        if (!(byte & 0x80)) break;
      }
      if (i > 0 && d == 0) return Status::DataLoss("compact layer: duplicate key");
      L += d;
      const uint64_t z = L % nz, xy = L / nz, y = xy % ny, x = xy / ny;
      if (x >= ny) return Status::DataLoss("compact layer: key outside the tile");
      keys.emplace_back(static_cast<int>(bx0 + int64_t(x)), static_cast<int>(by0 + int64_t(y)),
                        static_cast<int>(int64_t(zmin) + int64_t(z)));
    }
    if (p != varints.size()) return Status::DataLoss("compact layer: trailing bytes in the key stream");
  }
  std::string_view draco_bytes;
  r.GetBytes(r.remaining(), &draco_bytes);
  HDMAP_RETURN_IF_ERROR(CheckDracoPrefix(draco_bytes, expected));
  std::unique_ptr<draco::PointCloud> pc;
  try {
    draco::DecoderBuffer in;
    in.Init(draco_bytes.data(), draco_bytes.size());
    draco::Decoder dec;
    auto decoded = dec.DecodePointCloudFromBuffer(&in);
    if (!decoded.ok()) return Status::DataLoss(std::string("compact layer: draco: ") + decoded.status().error_msg());
    pc = std::move(decoded).value();
  } catch (const std::bad_alloc&) {
    return Status::DataLoss("compact layer: draco ran out of memory on a malformed stream");
  }
  if (pc->num_points() != expected) {
    return Status::DataLoss("compact layer: " + std::to_string(pc->num_points()) + " cells, header says " +
                            std::to_string(expected));
  }
  const draco::PointAttribute* ao = pc->GetAttributeByUniqueId(kAttOffset);
  const draco::PointAttribute* ae = pc->GetAttributeByUniqueId(kAttLogEig);
  const draco::PointAttribute* ar = pc->GetAttributeByUniqueId(kAttRot);
  const draco::PointAttribute* ac = pc->GetAttributeByUniqueId(kAttCount);
  const draco::PointAttribute* am = pc->GetAttributeByUniqueId(kAttLogEigMinor);
  if (!ao || !ae || !ar || !ac || !am || ao->num_components() != 3 ||
      ae->num_components() != 2 || ar->num_components() != 3 || ac->num_components() != 1 ||
      am->num_components() != 1) {
    return Status::DataLoss("compact layer: missing or malformed attributes");
  }
  for (uint32_t i = 0; i < expected; ++i) {
    const draco::PointIndex pi(i);
    float off[3] = {0, 0, 0}, eig[3] = {0, 0, 0}, rot[3] = {0, 0, 0};
    uint8_t count_q = 0;
    if (!ao->ConvertValue<float, 3>(ao->mapped_index(pi), off) ||
        !ae->ConvertValue<float, 2>(ae->mapped_index(pi), &eig[1]) || !am->ConvertValue<float, 1>(am->mapped_index(pi), eig) ||
        !ar->ConvertValue<float, 3>(ar->mapped_index(pi), rot) ||
        !ac->ConvertValue<uint8_t, 1>(ac->mapped_index(pi), &count_q)) {
      return Status::DataLoss("compact layer: unreadable attribute values");
    }
    const VoxelKey& key = keys[i];
    for (int c = 0; c < 3; ++c) {
      if (!std::isfinite(off[c]) || std::abs(off[c]) > 0.51f || !std::isfinite(eig[c]) || std::abs(eig[c]) > 60.0f ||
          !std::isfinite(rot[c]) || std::abs(rot[c]) > 1.0f) {
        return Status::DataLoss("compact layer: attribute value out of range");
      }
    }
    if (count_q > 128) return Status::DataLoss("compact layer: count out of range");
    const uint32_t count = static_cast<uint32_t>(std::lround(std::exp2(count_q / 4.0)));
    // Rebuild sums from mean, covariance and count: S = n·m, Q = (n−1)·Σ + n·m·mᵀ.
    const double n = count;
    const Vec3 m = Vec3(off[0], off[1], off[2]) * res;
    const Mat3 cov = Unparametrize(eig, rot);
    core::VoxelStats s;
    s.count = count;
    for (int c = 0; c < 3; ++c) s.sum[c] = n * m[c];
    s.SetSumSq((n - 1.0) * cov + n * m * m.transpose());
    if (!tile->AddStats(layer, key, s).ok()) return Status::DataLoss("compact layer: voxel outside the tile");
  }
  return Status::Ok();
}

Status Corrupt(const std::string& what) { return Status::DataLoss("tile blob: " + what); }

}  // namespace

const char* ProfileName(Profile p) { return p == Profile::kExact ? "exact" : p == Profile::kCompact ? "compact" : "?"; }

std::string ContentHash(std::string_view bytes) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(Hash64(bytes)));
  return buf;
}

Result<std::string> EncodeTile(const core::Tile& tile, const EncodeOptions& o) {
  if (o.map_id.size() > kMaxMapId) return Status::InvalidArgument("map id longer than 255 bytes");
  HDMAP_RETURN_IF_ERROR(tile.config().Validate());
  const auto& cfg = tile.config();
  if (cfg.ndt_resolutions.size() > kMaxLayers) return Status::InvalidArgument("more than 8 NDT layers");
  const CompactConfig& cc = o.compact;
  if (!(cc.position_step_m > 0.0) || !std::isfinite(cc.position_step_m)) {
    return Status::InvalidArgument("compact: position_step_m must be > 0");
  }
  for (int bits : {cc.log_eigen_bits, cc.log_eigen_minor_bits, cc.rotation_bits}) {
    if (bits < 2 || bits > 30) return Status::InvalidArgument("compact: quantization bits must be in [2, 30]");
  }
  if (cc.draco_speed < 0 || cc.draco_speed > 10) return Status::InvalidArgument("compact: draco_speed in [0, 10]");

  std::vector<std::string> blocks;
  std::vector<LayerInfo> layers;
  for (size_t li = 0; li < cfg.ndt_resolutions.size(); ++li) {
    const auto cells = tile.SortedCells(li);
    LayerInfo info{cfg.ndt_resolutions[li], 0, 0};
    if (o.profile == Profile::kExact) {
      blocks.push_back(EncodeExactLayer(cells));
      info.cells = static_cast<uint32_t>(cells.size());
    } else {
      HDMAP_ASSIGN_OR_RETURN(std::string b,
                             EncodeCompactLayer(cells, info.resolution, tile.key(), cfg.tile_size, cc, &info.cells));
      blocks.push_back(std::move(b));
    }
    info.bytes = static_cast<uint32_t>(blocks.back().size());
    layers.push_back(info);
  }
  LayerInfo ev{cfg.evidence_resolution, 0, 0};
  if (o.profile == Profile::kExact) {
    const auto e = tile.SortedEvidence();
    blocks.push_back(EncodeEvidence(e));
    ev.cells = static_cast<uint32_t>(e.size());
    ev.bytes = static_cast<uint32_t>(blocks.back().size());
  }
  blocks.push_back(EncodeProvenance(tile.provenance()));
  const uint32_t prov_count = static_cast<uint32_t>(tile.provenance().size());
  const uint32_t prov_bytes = static_cast<uint32_t>(blocks.back().size());
  std::string payload;
  for (const auto& b : blocks) payload += b;

  Writer h;
  h.PutBytes(std::string_view(kMagic, 4));
  h.Put<uint16_t>(kFormatVersion);
  h.Put<uint8_t>(static_cast<uint8_t>(o.profile));
  h.Put<uint8_t>(0);  // flags
  h.Put<uint32_t>(0);  // header size, patched below
  h.Put<int32_t>(tile.key().ix);
  h.Put<int32_t>(tile.key().iy);
  h.Put<double>(cfg.tile_size);
  h.Put<uint16_t>(static_cast<uint16_t>(o.map_id.size()));
  h.PutBytes(o.map_id);
  h.Put<uint8_t>(static_cast<uint8_t>(layers.size()));
  for (const auto& l : layers) {
    h.Put<double>(l.resolution);
    h.Put<uint32_t>(l.cells);
    h.Put<uint32_t>(l.bytes);
  }
  h.Put<double>(ev.resolution);
  h.Put<uint32_t>(ev.cells);
  h.Put<uint32_t>(ev.bytes);
  h.Put<uint32_t>(prov_count);
  h.Put<uint32_t>(prov_bytes);
  h.Put<uint64_t>(payload.size());
  h.Put<uint64_t>(0);  // hash, patched below
  std::string out = std::move(h.str());
  const uint32_t hs = static_cast<uint32_t>(out.size());
  std::memcpy(out.data() + 8, &hs, 4);
  out += payload;
  const uint64_t hash = BlobHash(out, hs);
  std::memcpy(out.data() + hs - 8, &hash, 8);
  return out;
}

Result<TileHeader> ReadHeader(std::string_view bytes, const DecodeOptions& o) {
  if (bytes.size() > o.max_bytes) return Status::InvalidArgument("tile blob larger than the configured maximum");
  Reader r(bytes);
  std::string_view magic;
  if (!r.GetBytes(4, &magic) || magic != std::string_view(kMagic, 4)) return Corrupt("bad magic");
  TileHeader h;
  uint8_t profile = 0, flags = 0;
  if (!r.Get(&h.format_version) || !r.Get(&profile) || !r.Get(&flags) || !r.Get(&h.header_size)) {
    return Corrupt("truncated header");
  }
  if (h.format_version != kFormatVersion) {
    return Status::InvalidArgument("unsupported tile format version " + std::to_string(h.format_version));
  }
  if (profile != 1 && profile != 2) return Corrupt("unknown profile " + std::to_string(profile));
  if (flags != 0) return Corrupt("unknown flags");
  h.profile = static_cast<Profile>(profile);
  uint16_t id_len = 0;
  std::string_view id;
  if (!r.Get(&h.key.ix) || !r.Get(&h.key.iy) || !r.Get(&h.tile_size) || !r.Get(&id_len) || id_len > kMaxMapId ||
      !r.GetBytes(id_len, &id)) {
    return Corrupt("truncated or invalid header (key, size, map id)");
  }
  h.map_id = std::string(id);
  if (!std::isfinite(h.tile_size) || !(h.tile_size > 0.0) || h.tile_size > 1e5) return Corrupt("invalid tile size");
  uint8_t n_layers = 0;
  if (!r.Get(&n_layers) || n_layers == 0 || n_layers > kMaxLayers) return Corrupt("invalid layer count");
  uint64_t total = 0;
  auto read_layer = [&](LayerInfo* l) {
    if (!r.Get(&l->resolution) || !r.Get(&l->cells) || !r.Get(&l->bytes)) return false;
    total += l->bytes;
    return true;
  };
  for (int i = 0; i < n_layers; ++i) {
    LayerInfo l;
    if (!read_layer(&l)) return Corrupt("truncated layer table");
    h.layers.push_back(l);
  }
  if (!read_layer(&h.evidence) || !r.Get(&h.provenance_count) || !r.Get(&h.provenance_bytes) ||
      !r.Get(&h.payload_size) || !r.Get(&h.payload_hash)) {
    return Corrupt("truncated header tail");
  }
  total += h.provenance_bytes;
  if (h.header_size != r.pos()) return Corrupt("header size mismatch");
  for (const auto& l : h.layers) {
    if (!std::isfinite(l.resolution) || !(l.resolution > 0.0) || l.resolution > h.tile_size) {
      return Corrupt("invalid layer resolution");
    }
    if (l.cells > o.max_cells_per_layer) return Status::InvalidArgument("tile blob: layer cell count over the limit");
    if (h.profile == Profile::kExact && uint64_t(l.cells) * kExactCellBytes != l.bytes) {
      return Corrupt("exact layer size does not match its cell count");
    }
  }
  if (!std::isfinite(h.evidence.resolution) || !(h.evidence.resolution > 0.0)) return Corrupt("invalid evidence resolution");
  if (h.evidence.cells > o.max_cells_per_layer) return Status::InvalidArgument("tile blob: evidence count over the limit");
  if (uint64_t(h.evidence.cells) * kEvidenceBytes != h.evidence.bytes) return Corrupt("evidence size mismatch");
  if (h.profile == Profile::kCompact && h.evidence.cells != 0) return Corrupt("compact tiles carry no evidence");
  if (h.provenance_count > o.max_provenance) return Status::InvalidArgument("tile blob: provenance over the limit");
  if (total != h.payload_size) return Corrupt("block sizes do not add up to the payload size");
  if (h.payload_size != r.remaining()) {
    return Corrupt("payload is " + std::to_string(r.remaining()) + " bytes, header says " +
                   std::to_string(h.payload_size));
  }
  core::TileConfig tc;
  tc.tile_size = h.tile_size;
  tc.ndt_resolutions.clear();
  for (const auto& l : h.layers) tc.ndt_resolutions.push_back(l.resolution);
  tc.evidence_resolution = h.evidence.resolution;
  if (!tc.Validate().ok()) return Corrupt("layer resolutions do not divide the tile size");
  return h;
}

Result<DecodedTile> DecodeTile(std::string_view bytes, const DecodeOptions& o) {
  HDMAP_ASSIGN_OR_RETURN(TileHeader h, ReadHeader(bytes, o));
  const std::string_view payload = bytes.substr(h.header_size);
  if (o.verify_hash && BlobHash(bytes, h.header_size) != h.payload_hash) return Corrupt("hash mismatch");
  core::TileConfig tc;
  tc.tile_size = h.tile_size;
  tc.ndt_resolutions.clear();
  for (const auto& l : h.layers) tc.ndt_resolutions.push_back(l.resolution);
  tc.evidence_resolution = h.evidence.resolution;
  core::Tile tile(h.key, tc);
  Reader r(payload);
  for (size_t li = 0; li < h.layers.size(); ++li) {
    std::string_view block;
    r.GetBytes(h.layers[li].bytes, &block);  // sizes were checked against the payload
    if (h.profile == Profile::kExact) {
      Reader b(block);
      VoxelKey prev = VoxelKey::Zero();
      for (uint32_t i = 0; i < h.layers[li].cells; ++i) {
        int32_t k[3] = {0, 0, 0};
        core::VoxelStats s;
        b.Get(&k[0]);
        b.Get(&k[1]);
        b.Get(&k[2]);
        b.Get(&s.count);
        for (double& v : s.sum) b.Get(&v);
        for (double& v : s.sum_sq) b.Get(&v);
        const VoxelKey key(k[0], k[1], k[2]);
        if (s.count == 0 || !FiniteAll(s.sum, 3) || !FiniteAll(s.sum_sq, 6)) return Corrupt("invalid cell statistics");
        if (i > 0 && !(std::tie(prev.x(), prev.y(), prev.z()) < std::tie(key.x(), key.y(), key.z()))) {
          return Corrupt("cells not strictly sorted by key");
        }
        prev = key;
        if (!tile.AddStats(li, key, s).ok()) return Corrupt("voxel outside the tile");
      }
    } else {
      HDMAP_RETURN_IF_ERROR(DecodeCompactLayer(block, li, h.layers[li].resolution, h.layers[li].cells, &tile));
    }
  }
  {
    std::string_view block;
    r.GetBytes(h.evidence.bytes, &block);
    Reader b(block);
    for (uint32_t i = 0; i < h.evidence.cells; ++i) {
      int32_t k[3] = {0, 0, 0};
      core::EvidenceCell c;
      b.Get(&k[0]);
      b.Get(&k[1]);
      b.Get(&k[2]);
      b.Get(&c.hits);
      b.Get(&c.misses);
      b.Get(&c.last_observed_ns);
      if (c.hits == 0 && c.misses == 0) return Corrupt("empty evidence cell");
      if (!tile.AddEvidence(VoxelKey(k[0], k[1], k[2]), c).ok()) return Corrupt("evidence voxel outside the tile");
    }
  }
  {
    std::string_view block;
    r.GetBytes(h.provenance_bytes, &block);
    Reader b(block);
    for (uint32_t i = 0; i < h.provenance_count; ++i) {
      uint16_t len = 0;
      std::string_view job;
      uint64_t n = 0;
      if (!b.Get(&len) || !b.GetBytes(len, &job) || !b.Get(&n)) return Corrupt("truncated provenance");
      if (tile.provenance().count(std::string(job))) return Corrupt("duplicate provenance entry");
      tile.AddProvenance(std::string(job), n);
    }
    if (b.remaining() != 0) return Corrupt("provenance block has trailing bytes");
  }
  if (h.profile == Profile::kExact && tile.NumEvidence() != h.evidence.cells) return Corrupt("duplicate evidence keys");
  for (size_t li = 0; li < h.layers.size(); ++li) {
    if (tile.NumCells(li) != h.layers[li].cells) return Corrupt("duplicate cell keys");
  }
  return DecodedTile{std::move(h), std::move(tile)};
}

}  // namespace hdmap::codec
