#include "hdmap/codec/tile_codec.hpp"

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/compression/expert_encode.h>
#include <draco/point_cloud/point_cloud_builder.h>
#include <xxhash.h>
#include <zlib.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <optional>
#include <tuple>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>

namespace hdmap::codec {
namespace {

using core::Mat3;
using core::Vec3;
using core::VoxelKey;

constexpr char kMagic[4] = {'H', 'D', 'M', 'T'};
constexpr size_t kMaxMapId = 255;
constexpr size_t kMaxLayers = 8;
constexpr size_t kExactCellBytes = 12 + 8 + 9 * 8;  // key, count, sum[3], sum_sq[6]
constexpr size_t kEvidenceBytes = 12 + 4 + 4 + 8;   // key, hits, misses, last_observed_ns
// Draco attribute unique ids in a compact layer.
enum : uint32_t { kAttOffset = 1, kAttLogEig = 2, kAttRot = 3, kAttCount = 4, kAttLogEigMinor = 5 };
// ... and in a predicted layer (v2): integer residuals against the prediction from the finer layer.
enum : uint32_t { kAttResOffset = 1, kAttResCov = 2, kAttResCount = 3 };
// v2 compact layer block modes, and how its keys are coded.
enum : uint8_t { kLayerPlain = 0, kLayerPredicted = 1 };
enum : uint8_t { kKeysLinear = 0, kKeysMasked = 1 };
// A predicted cell's covariance residual is the matrix log of the prediction-whitened covariance,
// clamped to ±kMaxLogResidual (e^24: far beyond any real mismatch).
constexpr double kMaxLogResidual = 24.0;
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
  Eigen::SelfAdjointEigenSolver<Mat3> es;
  es.computeDirect(cov);       // closed form: ~10× faster than the iterative solver, accurate enough here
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

// Counts travel as quarter-octaves, round(4·log2 n): clients need a weight, not the exact n.
uint8_t CountCode(uint64_t n) {
  return static_cast<uint8_t>(std::lround(4.0 * std::log2(static_cast<double>(std::max<uint64_t>(n, 1)))));
}
uint32_t CountFromCode(int q) {  // q in [0, 128]
  static const std::array<uint32_t, 129> table = [] {
    std::array<uint32_t, 129> t{};
    for (int i = 0; i <= 128; ++i)
      t[size_t(i)] = static_cast<uint32_t>(std::min(std::llround(std::exp2(i / 4.0)), 0xffffffffLL));
    return t;
  }();
  return table[static_cast<size_t>(std::clamp(q, 0, 128))];
}

// Sufficient statistics with this count, mean and (sample) covariance: S = n·m, Q = (n−1)·Σ + n·m·mᵀ.
core::VoxelStats StatsFromMoments(uint64_t count, const Vec3& m, const Mat3& cov) {
  const double n = static_cast<double>(count);
  core::VoxelStats s;
  s.count = count;
  for (int c = 0; c < 3; ++c) s.sum[c] = n * m[c];
  s.SetSumSq((n - 1.0) * cov + n * m * m.transpose());
  return s;
}

// The finer layer a layer is predicted from (v2): the next finer one whose resolution divides this
// one's by an integer 2..64 (so every fine voxel lies in exactly one coarse voxel). −1: none.
int PredictionSource(const std::vector<double>& res, size_t l, int* ratio) {
  int best = -1;
  for (size_t j = 0; j < res.size(); ++j) {
    if (!(res[j] < res[l])) continue;
    const double r = res[l] / res[j];
    const double ri = std::round(r);
    if (ri < 2 || ri > 64 || std::abs(r - ri) > 1e-9 * ri) continue;
    if (best < 0 || res[j] > res[static_cast<size_t>(best)]) {
      best = static_cast<int>(j);
      *ratio = static_cast<int>(ri);
    }
  }
  return best;
}

int64_t FloorDiv(int64_t a, int64_t b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }

bool KeyLess(const VoxelKey& a, const VoxelKey& b) {
  return std::tie(a.x(), a.y(), a.z()) < std::tie(b.x(), b.y(), b.z());
}

// The voxel `ratio` times coarser that contains voxel k.
VoxelKey ParentKey(const VoxelKey& k, int ratio) {
  return {static_cast<int>(FloorDiv(k.x(), ratio)), static_cast<int>(FloorDiv(k.y(), ratio)),
          static_cast<int>(FloorDiv(k.z(), ratio))};
}

// Index of k in keys sorted by KeyLess, or −1.
int64_t FindSorted(const std::vector<VoxelKey>& keys, const VoxelKey& k) {
  const auto it = std::lower_bound(keys.begin(), keys.end(), k, KeyLess);
  return it == keys.end() || *it != k ? -1 : static_cast<int64_t>(it - keys.begin());
}

// zlib at level 9; deflating a buffer in memory only fails on allocation.
Result<std::string> Deflate(std::string_view in) {
  uLongf zlen = compressBound(static_cast<uLong>(in.size()));
  std::string z(zlen, '\0');
  if (compress2(reinterpret_cast<Bytef*>(z.data()), &zlen, reinterpret_cast<const Bytef*>(in.data()),
                static_cast<uLong>(in.size()), 9) != Z_OK) {
    return Status::Internal("zlib: cannot compress");
  }
  z.resize(zlen);
  return z;
}

// Inflates into at most `max_size` bytes (the bound the caller derives from the header's counts).
bool Inflate(std::string_view z, size_t max_size, std::string* out) {
  out->assign(max_size, '\0');
  uLongf len = static_cast<uLongf>(out->size());
  if (uncompress(reinterpret_cast<Bytef*>(out->data()), &len, reinterpret_cast<const Bytef*>(z.data()),
                 static_cast<uLong>(z.size())) != Z_OK) {
    return false;
  }
  out->resize(len);
  return true;
}

// Each coarse cell's prediction: the sum of its fine cells' statistics (moved to the coarse
// voxel's centre). `fine` holds the fine layer as the decoder sees it (sent cells; counts as
// decoded); coarse cells without any fine cell get count 0.
std::vector<core::VoxelStats> PredictCoarse(const std::vector<VoxelKey>& coarse,
                                            const std::vector<core::KeyedStats>& fine, double res_fine,
                                            double res_coarse, int ratio) {
  std::vector<core::VoxelStats> pred(coarse.size());
  size_t last = coarse.size();  // consecutive fine cells often share their parent
  for (const auto& f : fine) {
    const VoxelKey parent = ParentKey(f.key, ratio);
    size_t i = last;
    if (i >= coarse.size() || coarse[i] != parent) {
      const int64_t found = FindSorted(coarse, parent);
      if (found < 0) continue;  // an orphan fine cell (statistics that do not nest)
      i = last = static_cast<size_t>(found);
    }
    const Vec3 fine_centre = (f.key.cast<double>() + Vec3::Constant(0.5)) * res_fine;
    const Vec3 coarse_centre = (parent.cast<double>() + Vec3::Constant(0.5)) * res_coarse;
    pred[i].Merge(f.stats.Shifted(coarse_centre - fine_centre));
  }
  return pred;
}

// What a predicted cell is coded against: mean (voxel units), covariance (regularized so its
// Cholesky factor exists) and count code. Without fine cells: the voxel centre, an isotropic
// quarter-voxel spread and count code 0.
struct Prediction {
  Vec3 offset;
  Mat3 L;  // Cholesky factor of the predicted covariance
  int count_code;
};

Prediction MakePrediction(const core::VoxelStats& p, double res) {
  Prediction r;
  Mat3 cov;
  if (p.count >= 2) {
    r.offset = p.Mean() / res;
    cov = p.Covariance();
    r.count_code = CountCode(p.count);
  } else {
    r.offset = Vec3::Zero();
    cov = Mat3::Identity() * (0.0625 * res * res);
    r.count_code = 0;
  }
  cov = 0.5 * (cov + cov.transpose());
  cov.diagonal().array() += 1e-6 * std::max(cov.trace(), 0.0) + 1e-12 * res * res;
  Eigen::LLT<Mat3> llt(cov);
  r.L = llt.info() == Eigen::Success ? Mat3(llt.matrixL()) : Mat3(Mat3::Identity() * (0.25 * res));
  return r;
}

// Symmetric matrix log / exp through the eigen-decomposition; eigenvalues clamped to e^±24.
Mat3 SymLog(const Mat3& a) {
  Eigen::SelfAdjointEigenSolver<Mat3> es;
  es.computeDirect(0.5 * (a + a.transpose()));
  Vec3 w = es.eigenvalues();
  for (int i = 0; i < 3; ++i) w[i] = std::clamp(std::log(std::max(w[i], 1e-300)), -kMaxLogResidual, kMaxLogResidual);
  return es.eigenvectors() * w.asDiagonal() * es.eigenvectors().transpose();
}
Mat3 SymExp(const Mat3& g) {
  Eigen::SelfAdjointEigenSolver<Mat3> es;
  es.computeDirect(0.5 * (g + g.transpose()));
  const Vec3 w = es.eigenvalues().array().exp();
  return es.eigenvectors() * w.asDiagonal() * es.eigenvectors().transpose();
}

constexpr int kCovIndex[6][2] = {{0, 0}, {1, 1}, {2, 2}, {0, 1}, {0, 2}, {1, 2}};

// Mean offsets travel in steps of position_step_m (as float32, the value both sides use).
// Returns the steps per voxel (res / step); false if the step is unusable at this resolution.
bool OffsetScale(float step, double res, double* scale) {
  if (!std::isfinite(step) || !(step > 0.0f) || !(double(step) <= res) || res / double(step) > double(1 << 24))
    return false;
  *scale = res / double(step);
  return true;
}

// The cells a compact layer sends (count ≥ min_count), sorted by key.
std::vector<core::KeyedStats> SentCells(const core::Tile& tile, size_t layer, uint32_t min_count) {
  std::vector<core::KeyedStats> cells = tile.SortedCells(layer);
  cells.erase(std::remove_if(cells.begin(), cells.end(), [&](const auto& c) { return c.stats.count < min_count; }),
              cells.end());
  return cells;
}

// Keys: cells are sorted by key (x, y, z); linear index L = ((x - bx)·NY + (y - by))·NZ + (z - zmin)
// increases, so the deltas are small varints that deflate well.
Status EncodeKeys(const std::vector<core::KeyedStats>& cells, double res, const core::TileKey& tk, double tile_size,
                  Writer* w) {
  if (cells.empty()) {
    w->Put<int32_t>(0);
    return Status::Ok();
  }
  const int32_t bx = static_cast<int32_t>(std::llround(tk.ix * tile_size / res));
  const int32_t by = static_cast<int32_t>(std::llround(tk.iy * tile_size / res));
  int32_t zmin = std::numeric_limits<int32_t>::max(), zmax = std::numeric_limits<int32_t>::min();
  for (const auto& c : cells) {
    zmin = std::min(zmin, c.key.z());
    zmax = std::max(zmax, c.key.z());
  }
  const uint64_t ny = static_cast<uint64_t>(std::llround(tile_size / res));
  const uint64_t nz = static_cast<uint64_t>(int64_t(zmax) - zmin + 1);
  std::string varints;
  uint64_t prev = 0;
  for (size_t i = 0; i < cells.size(); ++i) {
    const VoxelKey& k = cells[i].key;
    const uint64_t L = (uint64_t(k.x() - bx) * ny + uint64_t(k.y() - by)) * nz + uint64_t(k.z() - zmin);
    uint64_t d = i == 0 ? L : L - prev;
    prev = L;
    while (d >= 0x80) {
      varints.push_back(static_cast<char>((d & 0x7f) | 0x80));
      d >>= 7;
    }
    varints.push_back(static_cast<char>(d));
  }
  HDMAP_ASSIGN_OR_RETURN(std::string z, Deflate(varints));
  w->Put<int32_t>(zmin);
  w->Put<uint32_t>(static_cast<uint32_t>(nz));
  w->Put<uint32_t>(static_cast<uint32_t>(z.size()));
  w->PutBytes(z);
  return Status::Ok();
}

Status DecodeKeys(Reader* r, uint32_t expected, double res, const core::Tile& tile, std::vector<VoxelKey>* keys) {
  int32_t zmin = 0;
  if (!r->Get(&zmin)) return Status::DataLoss("compact layer: truncated");
  if (expected == 0) return Status::Ok();
  uint32_t nz = 0, zbytes = 0;
  std::string_view zkeys;
  if (!r->Get(&nz) || !r->Get(&zbytes) || !r->GetBytes(zbytes, &zkeys) || nz == 0 || nz > (1u << 24)) {
    return Status::DataLoss("compact layer: truncated or invalid key block");
  }
  std::string varints;
  if (!Inflate(zkeys, size_t(expected) * kMaxVarintBytes, &varints)) {
    return Status::DataLoss("compact layer: corrupt key block");
  }
  const uint64_t ny = static_cast<uint64_t>(std::llround(tile.config().tile_size / res));
  const int64_t bx0 = std::llround(tile.key().ix * tile.config().tile_size / res);
  const int64_t by0 = std::llround(tile.key().iy * tile.config().tile_size / res);
  keys->reserve(expected);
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
    keys->emplace_back(static_cast<int>(bx0 + int64_t(x)), static_cast<int>(by0 + int64_t(y)),
                       static_cast<int>(int64_t(zmin) + int64_t(z)));
  }
  if (p != varints.size()) return Status::DataLoss("compact layer: trailing bytes in the key stream");
  return Status::Ok();
}

// ---- v2 quantization (ours, not Draco's: the encoder must know exactly what the decoder will
// rebuild, since coarser layers are predicted from it) ----

// Per plain layer: bits and ranges, as Draco's own quantization would choose them (a minimum
// per component, one step over the largest component range).
struct PlainQuant {
  uint8_t eig_bits = 2, minor_bits = 2, rot_bits = 2;
  float off_step = 0.001f;  // metres
  float eig_lo[2] = {0, 0}, minor_lo = 0, rot_lo[3] = {0, 0, 0};
  float eig_step = 1, minor_step = 1, rot_step = 1;

  void Write(Writer* w) const {
    for (uint8_t b : {eig_bits, minor_bits, rot_bits}) w->Put<uint8_t>(b);
    w->Put<float>(off_step);
    for (float v : {eig_lo[0], eig_lo[1], eig_step, minor_lo, minor_step, rot_lo[0], rot_lo[1], rot_lo[2], rot_step}) {
      w->Put<float>(v);
    }
  }
  bool Read(Reader* r) {
    float* f[] = {&eig_lo[0], &eig_lo[1], &eig_step,  &minor_lo, &minor_step,
                  &rot_lo[0], &rot_lo[1], &rot_lo[2], &rot_step};
    for (uint8_t* b : {&eig_bits, &minor_bits, &rot_bits}) {
      if (!r->Get(b)) return false;
    }
    if (!r->Get(&off_step)) return false;
    for (float* v : f) {
      if (!r->Get(v) || !std::isfinite(*v) || std::abs(*v) > 1e4f) return false;
    }
    return eig_bits >= 2 && eig_bits <= 30 && minor_bits >= 2 && minor_bits <= 30 && rot_bits >= 2 && rot_bits <= 30 &&
           eig_step > 0 && minor_step > 0 && rot_step > 0;
  }
};

// A plain cell in integers: offset in steps of off_step around the voxel centre, the rest
// as steps above the layer's minima.
struct PlainInts {
  int32_t off[3] = {0, 0, 0}, eig[2] = {0, 0}, minor = 0, rot[3] = {0, 0, 0};
  uint8_t count = 0;
};

// A plain cell's parameters before quantization.
struct PlainParams {
  double off[3];
  float log_eig[3];  // ascending
  float rot[3];
};

// Draco's rule: per-component minima, one step = (largest component range) / (2^bits − 1).
template <typename Get>
void ChooseRange(size_t count, int n, int bits, Get get, float* lo, float* step) {
  double range = 0;
  for (int c = 0; c < n; ++c) {
    double mn = std::numeric_limits<double>::max(), mx = std::numeric_limits<double>::lowest();
    for (size_t i = 0; i < count; ++i) {
      mn = std::min(mn, get(i, c));
      mx = std::max(mx, get(i, c));
    }
    lo[c] = static_cast<float>(mn);
    range = std::max(range, mx - double(lo[c]));
  }
  *step = range > 0 ? static_cast<float>(range / double((1u << bits) - 1)) : 1.0f;
  if (!(*step > 0)) *step = 1.0f;
}

// Steps above `lo`, centred on zero (q − 2^(bits−1)): Draco codes integers without a prediction
// as signed (zigzag), so a centred range costs no extra bit.
int32_t QuantizeAbove(double v, float lo, float step, int bits) {
  const double q = std::round((v - double(lo)) / double(step));
  return static_cast<int32_t>(std::clamp(q, 0.0, double((1u << bits) - 1))) - (int32_t(1) << (bits - 1));
}
double Dequantize(int32_t q, float lo, float step, int bits) {
  return double(lo) + double(q + (int32_t(1) << (bits - 1))) * double(step);
}

// V·diag(ev)·Vᵀ for the rotation V of quaternion (w, x, y, z), w = √(1 − x² − y² − z²)
// (normalized when x² + y² + z² > 1); written out: this runs once per decoded cell.
Mat3 FromEigen(const Vec3& ev, const double rot[3]) {
  double x = rot[0], y = rot[1], z = rot[2];
  const double r2 = x * x + y * y + z * z;
  double w = 0;
  if (r2 < 1.0) {
    w = std::sqrt(1.0 - r2);
  } else {
    const double k = 1.0 / std::sqrt(r2);
    x *= k, y *= k, z *= k;
  }
  const double V[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)},
                          {2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)},
                          {2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)}};
  Mat3 m;
  for (int i = 0; i < 3; ++i) {
    for (int j = i; j < 3; ++j) {
      m(i, j) = m(j, i) = V[i][0] * ev[0] * V[j][0] + V[i][1] * ev[1] * V[j][1] + V[i][2] * ev[2] * V[j][2];
    }
  }
  return m;
}

// Format v1's covariance parametrization as Draco dequantized it (floats).
Mat3 Unparametrize(const float log_eig[3], const float rot[3]) {
  const double r[3] = {rot[0], rot[1], rot[2]};
  return FromEigen(Vec3(std::exp(double(log_eig[0])), std::exp(double(log_eig[1])), std::exp(double(log_eig[2]))), r);
}

// exp of a quantized log-eigenvalue, memoized per layer (a layer has at most 2^bits distinct
// values and usually fewer cells than that many exps would cost). Same value as std::exp.
class ExpCache {
 public:
  double Get(int32_t q, float lo, float step, int bits) {
    const size_t i = static_cast<size_t>(q + (int32_t(1) << (bits - 1)));
    if (bits > 12) return std::exp(Dequantize(q, lo, step, bits));
    if (v_.empty()) v_.assign(size_t(1) << bits, std::numeric_limits<double>::quiet_NaN());
    if (std::isnan(v_[i])) v_[i] = std::exp(Dequantize(q, lo, step, bits));
    return v_[i];
  }

 private:
  std::vector<double> v_;
};

struct PlainCaches {
  ExpCache eig[2], minor;
};

// The statistics the decoder rebuilds from a plain cell's integers (false: out of range).
// `s`: OffsetScale(p.off_step, res), checked once per layer by the caller.
bool ReconstructPlain(const PlainInts& q, const PlainQuant& p, double res, double s, PlainCaches* cache,
                      core::VoxelStats* out) {
  const double max_offset = 0.5 * s + 2.0;  // steps: half a voxel, plus rounding slack
  const auto in = [](int32_t v, int bits) {
    return v >= -(int32_t(1) << (bits - 1)) && v < (int32_t(1) << (bits - 1));
  };
  for (int c = 0; c < 3; ++c) {
    if (std::abs(q.off[c]) > max_offset || !in(q.rot[c], p.rot_bits)) return false;
  }
  if (!in(q.eig[0], p.eig_bits) || !in(q.eig[1], p.eig_bits) || !in(q.minor, p.minor_bits) || q.count > 128)
    return false;
  const Vec3 m(q.off[0] / s, q.off[1] / s, q.off[2] / s);
  const double le[3] = {Dequantize(q.minor, p.minor_lo, p.minor_step, p.minor_bits),
                        Dequantize(q.eig[0], p.eig_lo[0], p.eig_step, p.eig_bits),
                        Dequantize(q.eig[1], p.eig_lo[1], p.eig_step, p.eig_bits)};
  double rot[3];
  for (int c = 0; c < 3; ++c) rot[c] = Dequantize(q.rot[c], p.rot_lo[c], p.rot_step, p.rot_bits);
  for (int c = 0; c < 3; ++c) {
    if (!(std::abs(le[c]) <= 60.0) || !(std::abs(rot[c]) <= 1.01)) return false;
  }
  const Vec3 ev(cache->minor.Get(q.minor, p.minor_lo, p.minor_step, p.minor_bits),
                cache->eig[0].Get(q.eig[0], p.eig_lo[0], p.eig_step, p.eig_bits),
                cache->eig[1].Get(q.eig[1], p.eig_lo[1], p.eig_step, p.eig_bits));
  *out = StatsFromMoments(CountFromCode(q.count), m * res, FromEigen(ev, rot));
  return true;
}

// A predicted cell in integers (see EncodePredictedCells).
struct PredInts {
  int32_t off[3] = {0, 0, 0}, cov[6] = {0, 0, 0, 0, 0, 0}, count = 0;
};

bool ReconstructPredicted(const PredInts& q, const Prediction& p, double off_scale, double cov_step, double res,
                          core::VoxelStats* out) {
  Vec3 m;
  for (int c = 0; c < 3; ++c) m[c] = p.offset[c] + q.off[c] / off_scale;
  if (!(m.cwiseAbs().maxCoeff() <= 0.51)) return false;
  Mat3 g;
  for (int k = 0; k < 6; ++k) {
    const double v = q.cov[k] * cov_step;
    if (!(std::abs(v) <= kMaxLogResidual + 1.0)) return false;
    g(kCovIndex[k][0], kCovIndex[k][1]) = g(kCovIndex[k][1], kCovIndex[k][0]) = v;
  }
  const int code = p.count_code + q.count;
  if (code < 0 || code > 128) return false;
  *out = StatsFromMoments(CountFromCode(code), m * res, p.L * SymExp(g) * p.L.transpose());
  return true;
}

// Keys of a layer as child masks of the layer twice as coarse (v2): one byte per coarse cell
// (bit 4·dx + 2·dy + dz set when that child is sent), deflated. A sent fine cell always has a
// sent parent (the parent holds all its points); when one does not (statistics that do not
// nest), the layer falls back to linear keys. Returns false in that case.
bool EncodeChildMasks(const std::vector<core::KeyedStats>& fine, const std::vector<VoxelKey>& coarse, Writer* w) {
  std::string masks(coarse.size(), '\0');
  for (const auto& f : fine) {
    const VoxelKey parent = ParentKey(f.key, 2);
    const int64_t i = FindSorted(coarse, parent);
    if (i < 0) return false;
    const VoxelKey d = f.key - 2 * parent;
    masks[static_cast<size_t>(i)] |= static_cast<char>(1 << (4 * d.x() + 2 * d.y() + d.z()));
  }
  auto z = Deflate(masks);
  if (!z.ok()) return false;
  w->Put<uint32_t>(static_cast<uint32_t>(z->size()));
  w->PutBytes(*z);
  return true;
}

Status DecodeChildMasks(Reader* r, uint32_t expected, const std::vector<VoxelKey>& coarse,
                        std::vector<VoxelKey>* keys) {
  uint32_t zbytes = 0;
  std::string_view z;
  if (!r->Get(&zbytes) || !r->GetBytes(zbytes, &z)) return Status::DataLoss("compact layer: truncated key masks");
  std::string masks;
  if (coarse.empty() || !Inflate(z, coarse.size(), &masks) || masks.size() != coarse.size()) {
    return Status::DataLoss("compact layer: corrupt key masks");
  }
  size_t n = 0;
  for (char m : masks) n += static_cast<size_t>(__builtin_popcount(static_cast<unsigned char>(m)));
  if (n != expected)
    return Status::DataLoss("compact layer: key masks hold " + std::to_string(n) + " cells, header says " +
                            std::to_string(expected));
  // Children in sorted (x, y, z) order without a sort: per run of coarse cells with the same x,
  // child x = 2x + dx; within it per run with the same y, child y = 2y + dy; then z in order.
  keys->reserve(n);
  for (size_t x0 = 0; x0 < coarse.size();) {
    size_t x1 = x0;
    while (x1 < coarse.size() && coarse[x1].x() == coarse[x0].x()) ++x1;
    for (int dx = 0; dx < 2; ++dx) {
      for (size_t y0 = x0; y0 < x1;) {
        size_t y1 = y0;
        while (y1 < x1 && coarse[y1].y() == coarse[y0].y()) ++y1;
        for (int dy = 0; dy < 2; ++dy) {
          for (size_t i = y0; i < y1; ++i) {
            const auto m = static_cast<unsigned char>(masks[i]);
            for (int dz = 0; dz < 2; ++dz) {
              if (!(m & (1u << (4 * dx + 2 * dy + dz)))) continue;
              const int64_t c[3] = {2 * int64_t(coarse[i].x()) + dx, 2 * int64_t(coarse[i].y()) + dy,
                                    2 * int64_t(coarse[i].z()) + dz};
              for (int64_t v : c) {
                if (v < std::numeric_limits<int32_t>::min() || v > std::numeric_limits<int32_t>::max()) {
                  return Status::DataLoss("compact layer: key outside the voxel range");
                }
              }
              keys->emplace_back(static_cast<int>(c[0]), static_cast<int>(c[1]), static_cast<int>(c[2]));
            }
          }
        }
        y0 = y1;
      }
    }
    x0 = x1;
  }
  return Status::Ok();
}

// The layer whose keys this layer's are coded under (v2): the one predicted from it, when twice
// as coarse. −1: none.
int KeyParent(const std::vector<double>& res, size_t layer, bool predict) {
  if (!predict) return -1;
  for (size_t t = 0; t < res.size(); ++t) {
    int ratio = 0;
    if (PredictionSource(res, t, &ratio) == int(layer) && ratio == 2) return static_cast<int>(t);
  }
  return -1;
}

Result<std::string> EncodeDraco(draco::PointCloudBuilder* b, const std::vector<std::pair<int, uint32_t>>& ids,
                                const std::function<void(draco::ExpertEncoder*)>& configure, int speed) {
  std::unique_ptr<draco::PointCloud> pc = b->Finalize(false);
  if (!pc) return Status::Internal("draco: cannot build the point cloud");
  for (const auto& [a, id] : ids) pc->attribute(a)->set_unique_id(id);
  draco::ExpertEncoder ex(*pc);
  // Sequential: keeps the sorted order (decoding needs no reordering) and delta-predicts each
  // attribute along it; measured smaller and faster than the kd-tree here (docs/benchmarks.md).
  ex.SetEncodingMethod(draco::POINT_CLOUD_SEQUENTIAL_ENCODING);
  ex.SetSpeedOptions(speed, speed);
  configure(&ex);
  draco::EncoderBuffer buf;
  const draco::Status st = ex.EncodeToBuffer(&buf);
  if (!st.ok()) return Status::Internal(std::string("draco encode: ") + st.error_msg());
  return std::string(buf.data(), buf.size());
}

// A plain layer (v2): PlainQuant, then Draco with the integers (delta-coded along the sorted
// cells). `view` receives the cells as the decoder will rebuild them.
Result<std::string> EncodePlainCells(const std::vector<core::KeyedStats>& cells, double res, const CompactConfig& cfg,
                                     std::vector<core::KeyedStats>* view) {
  std::vector<PlainParams> pp(cells.size());
  for (size_t i = 0; i < cells.size(); ++i) {
    const Vec3 m = cells[i].stats.Mean();
    for (int c = 0; c < 3; ++c) pp[i].off[c] = m[c] / res;  // in voxel units, [-0.5, 0.5]
    Parametrize(cells[i].stats.Covariance(), cfg.eigen_floor_ratio, pp[i].log_eig, pp[i].rot);
    bool finite = true;
    for (int c = 0; c < 3; ++c) {
      finite = finite && std::isfinite(pp[i].off[c]) && std::isfinite(pp[i].log_eig[c]) && std::isfinite(pp[i].rot[c]);
    }
    if (!finite) return Status::InvalidArgument("compact: a cell has non-finite statistics");
  }
  PlainQuant pq;
  pq.off_step = static_cast<float>(cfg.position_step_m);
  double s = 0;
  if (!OffsetScale(pq.off_step, res, &s))
    return Status::InvalidArgument("compact: position_step_m unusable at this resolution");
  pq.eig_bits = static_cast<uint8_t>(cfg.log_eigen_bits);
  pq.minor_bits = static_cast<uint8_t>(cfg.log_eigen_minor_bits);
  pq.rot_bits = static_cast<uint8_t>(cfg.rotation_bits);
  ChooseRange(
      cells.size(), 2, pq.eig_bits, [&](size_t i, int c) { return double(pp[i].log_eig[1 + c]); }, pq.eig_lo,
      &pq.eig_step);
  ChooseRange(
      cells.size(), 1, pq.minor_bits, [&](size_t i, int) { return double(pp[i].log_eig[0]); }, &pq.minor_lo,
      &pq.minor_step);
  ChooseRange(
      cells.size(), 3, pq.rot_bits, [&](size_t i, int c) { return double(pp[i].rot[c]); }, pq.rot_lo, &pq.rot_step);
  draco::PointCloudBuilder b;
  b.Start(static_cast<draco::PointIndex::ValueType>(cells.size()));
  const int a_off = b.AddAttribute(draco::GeometryAttribute::GENERIC, 3, draco::DT_INT32);
  const int a_eig = b.AddAttribute(draco::GeometryAttribute::GENERIC, 2, draco::DT_INT32);
  const int a_rot = b.AddAttribute(draco::GeometryAttribute::GENERIC, 3, draco::DT_INT32);
  const int a_cnt = b.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_UINT8);
  const int a_min = b.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_INT32);
  if (view) view->reserve(cells.size());
  PlainCaches caches;
  for (size_t i = 0; i < cells.size(); ++i) {
    PlainInts q;
    for (int c = 0; c < 3; ++c) q.off[c] = static_cast<int32_t>(std::lround(pp[i].off[c] * s));
    for (int c = 0; c < 2; ++c) q.eig[c] = QuantizeAbove(pp[i].log_eig[1 + c], pq.eig_lo[c], pq.eig_step, pq.eig_bits);
    q.minor = QuantizeAbove(pp[i].log_eig[0], pq.minor_lo, pq.minor_step, pq.minor_bits);
    for (int c = 0; c < 3; ++c) q.rot[c] = QuantizeAbove(pp[i].rot[c], pq.rot_lo[c], pq.rot_step, pq.rot_bits);
    q.count = CountCode(std::min<uint64_t>(cells[i].stats.count, std::numeric_limits<uint32_t>::max()));
    if (view) {  // only a prediction source needs it
      core::VoxelStats rebuilt;
      if (!ReconstructPlain(q, pq, res, s, &caches, &rebuilt)) {
        return Status::Internal("compact: a cell does not survive quantization");
      }
      view->push_back({cells[i].key, rebuilt});
    }
    const draco::PointIndex pi(static_cast<uint32_t>(i));
    b.SetAttributeValueForPoint(a_off, pi, q.off);
    b.SetAttributeValueForPoint(a_eig, pi, q.eig);
    b.SetAttributeValueForPoint(a_min, pi, &q.minor);
    b.SetAttributeValueForPoint(a_rot, pi, q.rot);
    b.SetAttributeValueForPoint(a_cnt, pi, &q.count);
  }
  Writer w;
  pq.Write(&w);
  HDMAP_ASSIGN_OR_RETURN(
      std::string d,
      EncodeDraco(
          &b,
          {{a_off, kAttOffset}, {a_eig, kAttLogEig}, {a_rot, kAttRot}, {a_cnt, kAttCount}, {a_min, kAttLogEigMinor}},
          [](draco::ExpertEncoder*) {}, cfg.draco_speed));
  w.PutBytes(d);
  return std::move(w.str());
}

// A predicted layer (v2): each cell as integer residuals against its prediction from the finer
// layer (as decoded) — mean offset in steps of res/2^bits, the matrix log of the covariance
// whitened by the prediction's Cholesky factor in steps of cov_step, and the count code's
// difference. Where the fine cells hold all of a coarse cell's points the residuals are ~0 and
// cost a few bits. `view` receives the cells as the decoder will rebuild them.
Result<std::string> EncodePredictedCells(const std::vector<core::KeyedStats>& cells,
                                         const std::vector<core::VoxelStats>& pred, double res,
                                         const CompactConfig& cfg, std::vector<core::KeyedStats>* view) {
  const float off_step = static_cast<float>(cfg.position_step_m);
  double scale = 0;
  if (!OffsetScale(off_step, res, &scale))
    return Status::InvalidArgument("compact: position_step_m unusable at this resolution");
  const double cov_step = static_cast<double>(static_cast<float>(cfg.coarse_cov_step));
  draco::PointCloudBuilder b;
  b.Start(static_cast<draco::PointIndex::ValueType>(cells.size()));
  const int a_off = b.AddAttribute(draco::GeometryAttribute::GENERIC, 3, draco::DT_INT32);
  const int a_cov = b.AddAttribute(draco::GeometryAttribute::GENERIC, 6, draco::DT_INT32);
  const int a_cnt = b.AddAttribute(draco::GeometryAttribute::GENERIC, 1, draco::DT_INT32);
  if (view) view->reserve(cells.size());
  for (size_t i = 0; i < cells.size(); ++i) {
    const core::VoxelStats& t = cells[i].stats;
    const Prediction p = MakePrediction(pred[i], res);
    PredInts q;
    const Vec3 m = t.Mean() / res;
    for (int c = 0; c < 3; ++c) q.off[c] = static_cast<int32_t>(std::lround((m[c] - p.offset[c]) * scale));
    // A = L⁻¹ Σ L⁻ᵀ (≈ I when the prediction is right); the residual is log A.
    const auto Lt = p.L.triangularView<Eigen::Lower>();
    const Mat3 x = Lt.solve(t.Covariance());
    const Mat3 g = SymLog(Lt.solve(x.transpose()).transpose());
    for (int k = 0; k < 6; ++k) {
      q.cov[k] = static_cast<int32_t>(std::lround(g(kCovIndex[k][0], kCovIndex[k][1]) / cov_step));
    }
    q.count = int32_t(CountCode(std::min<uint64_t>(t.count, std::numeric_limits<uint32_t>::max()))) - p.count_code;
    if (view) {  // only a prediction source (a chain of layers) needs it
      core::VoxelStats rebuilt;
      if (!ReconstructPredicted(q, p, scale, cov_step, res, &rebuilt)) {
        return Status::Internal("compact: a cell does not survive quantization");
      }
      view->push_back({cells[i].key, rebuilt});
    }
    const draco::PointIndex pi(static_cast<uint32_t>(i));
    b.SetAttributeValueForPoint(a_off, pi, q.off);
    b.SetAttributeValueForPoint(a_cov, pi, q.cov);
    b.SetAttributeValueForPoint(a_cnt, pi, &q.count);
  }
  Writer w;
  w.Put<float>(off_step);
  w.Put<float>(static_cast<float>(cov_step));
  HDMAP_ASSIGN_OR_RETURN(std::string d, EncodeDraco(
                                            &b, {{a_off, kAttResOffset}, {a_cov, kAttResCov}, {a_cnt, kAttResCount}},
                                            [&](draco::ExpertEncoder* ex) {
                                              // Residuals are independent from cell to cell: a delta would add noise.
                                              for (int a : {a_off, a_cov, a_cnt}) {
                                                ex->SetAttributePredictionScheme(a, draco::PREDICTION_NONE);
                                              }
                                            },
                                            cfg.draco_speed));
  w.PutBytes(d);
  return std::move(w.str());
}

// One compact layer block (v2): mode byte [+ source layer], keys, then the plain or predicted
// cells. `views` holds the finer layers as the decoder will rebuild them; this layer's is
// stored into views[layer].
Result<std::string> EncodeCompactLayer(const std::vector<std::vector<core::KeyedStats>>& sent,
                                       const std::vector<double>& res, size_t layer, const core::TileKey& tk,
                                       double tile_size, const CompactConfig& cfg,
                                       std::vector<std::vector<core::KeyedStats>>* views) {
  const std::vector<core::KeyedStats>& cells = sent[layer];
  int ratio = 0;
  const int source = cfg.predict_coarse_layers ? PredictionSource(res, layer, &ratio) : -1;
  const bool predicted = source >= 0 && !cells.empty();
  Writer w;
  w.Put<uint8_t>(predicted ? kLayerPredicted : kLayerPlain);
  if (predicted) w.Put<uint8_t>(static_cast<uint8_t>(source));
  // Keys: as child masks of the layer twice as coarse when there is one and they nest, else linear.
  const int kp = cells.empty() ? -1 : KeyParent(res, layer, cfg.predict_coarse_layers);
  bool masked = false;
  if (kp >= 0) {
    std::vector<VoxelKey> coarse;
    coarse.reserve(sent[static_cast<size_t>(kp)].size());
    for (const auto& c : sent[static_cast<size_t>(kp)]) coarse.push_back(c.key);
    Writer m;
    m.Put<uint8_t>(kKeysMasked);
    m.Put<uint8_t>(static_cast<uint8_t>(kp));
    masked = EncodeChildMasks(cells, coarse, &m);
    if (masked) w.PutBytes(m.str());
  }
  if (!masked) {
    w.Put<uint8_t>(kKeysLinear);
    HDMAP_RETURN_IF_ERROR(EncodeKeys(cells, res[layer], tk, tile_size, &w));
  }
  if (cells.empty()) return std::move(w.str());
  // Only a layer that another is predicted from needs its decoded form.
  bool is_source = false;
  for (size_t l = 0; l < res.size() && cfg.predict_coarse_layers; ++l) {
    int r = 0;
    is_source = is_source || PredictionSource(res, l, &r) == int(layer);
  }
  std::vector<core::KeyedStats>* view = is_source ? &(*views)[layer] : nullptr;
  std::string d;
  if (predicted) {
    std::vector<VoxelKey> keys;
    keys.reserve(cells.size());
    for (const auto& c : cells) keys.push_back(c.key);
    const auto pred =
        PredictCoarse(keys, (*views)[static_cast<size_t>(source)], res[static_cast<size_t>(source)], res[layer], ratio);
    HDMAP_ASSIGN_OR_RETURN(d, EncodePredictedCells(cells, pred, res[layer], cfg, view));
  } else {
    HDMAP_ASSIGN_OR_RETURN(d, EncodePlainCells(cells, res[layer], cfg, view));
  }
  w.PutBytes(d);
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

Result<std::unique_ptr<draco::PointCloud>> DecodeDraco(std::string_view bytes, uint32_t expected) {
  HDMAP_RETURN_IF_ERROR(CheckDracoPrefix(bytes, expected));
  std::unique_ptr<draco::PointCloud> pc;
  try {
    draco::DecoderBuffer in;
    in.Init(bytes.data(), bytes.size());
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
  return pc;
}

// Looks up attributes by unique id with their component counts; null if any is missing or malformed.
bool Attributes(const draco::PointCloud& pc, std::initializer_list<std::pair<uint32_t, int>> want,
                std::vector<const draco::PointAttribute*>* out) {
  for (const auto& [id, n] : want) {
    const draco::PointAttribute* a = pc.GetAttributeByUniqueId(id);
    if (!a || a->num_components() != n) return false;
    out->push_back(a);
  }
  return true;
}

// Format v1 plain layers: Draco-quantized float attributes.
Status DecodePlainCellsV1(const draco::PointCloud& pc, const std::vector<VoxelKey>& keys, double res,
                          std::vector<core::KeyedStats>* out) {
  std::vector<const draco::PointAttribute*> a;
  if (!Attributes(pc, {{kAttOffset, 3}, {kAttLogEig, 2}, {kAttRot, 3}, {kAttCount, 1}, {kAttLogEigMinor, 1}}, &a)) {
    return Status::DataLoss("compact layer: missing or malformed attributes");
  }
  for (uint32_t i = 0; i < keys.size(); ++i) {
    const draco::PointIndex pi(i);
    float off[3] = {0, 0, 0}, eig[3] = {0, 0, 0}, rot[3] = {0, 0, 0};
    uint8_t count_q = 0;
    if (!a[0]->ConvertValue<float, 3>(a[0]->mapped_index(pi), off) ||
        !a[1]->ConvertValue<float, 2>(a[1]->mapped_index(pi), &eig[1]) ||
        !a[4]->ConvertValue<float, 1>(a[4]->mapped_index(pi), eig) ||
        !a[2]->ConvertValue<float, 3>(a[2]->mapped_index(pi), rot) ||
        !a[3]->ConvertValue<uint8_t, 1>(a[3]->mapped_index(pi), &count_q)) {
      return Status::DataLoss("compact layer: unreadable attribute values");
    }
    for (int c = 0; c < 3; ++c) {
      if (!std::isfinite(off[c]) || std::abs(off[c]) > 0.51f || !std::isfinite(eig[c]) || std::abs(eig[c]) > 60.0f ||
          !std::isfinite(rot[c]) || std::abs(rot[c]) > 1.0f) {
        return Status::DataLoss("compact layer: attribute value out of range");
      }
    }
    if (count_q > 128) return Status::DataLoss("compact layer: count out of range");
    out->push_back({keys[i], StatsFromMoments(CountFromCode(count_q), Vec3(off[0], off[1], off[2]) * res,
                                              Unparametrize(eig, rot))});
  }
  return Status::Ok();
}

Status DecodePlainCells(Reader* r, const std::vector<VoxelKey>& keys, double res, std::vector<core::KeyedStats>* out) {
  PlainQuant pq;
  double scale = 0;
  if (!pq.Read(r) || !OffsetScale(pq.off_step, res, &scale)) {
    return Status::DataLoss("compact layer: invalid quantization parameters");
  }
  std::string_view d;
  r->GetBytes(r->remaining(), &d);
  HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<draco::PointCloud> pc, DecodeDraco(d, static_cast<uint32_t>(keys.size())));
  std::vector<const draco::PointAttribute*> a;
  if (!Attributes(*pc, {{kAttOffset, 3}, {kAttLogEig, 2}, {kAttRot, 3}, {kAttCount, 1}, {kAttLogEigMinor, 1}}, &a)) {
    return Status::DataLoss("compact layer: missing or malformed attributes");
  }
  PlainCaches caches;
  for (uint32_t i = 0; i < keys.size(); ++i) {
    const draco::PointIndex pi(i);
    PlainInts q;
    core::VoxelStats s;
    if (!a[0]->ConvertValue<int32_t, 3>(a[0]->mapped_index(pi), q.off) ||
        !a[1]->ConvertValue<int32_t, 2>(a[1]->mapped_index(pi), q.eig) ||
        !a[2]->ConvertValue<int32_t, 3>(a[2]->mapped_index(pi), q.rot) ||
        !a[3]->ConvertValue<uint8_t, 1>(a[3]->mapped_index(pi), &q.count) ||
        !a[4]->ConvertValue<int32_t, 1>(a[4]->mapped_index(pi), &q.minor)) {
      return Status::DataLoss("compact layer: unreadable attribute values");
    }
    if (!ReconstructPlain(q, pq, res, scale, &caches, &s))
      return Status::DataLoss("compact layer: attribute value out of range");
    out->push_back({keys[i], s});
  }
  return Status::Ok();
}

Status DecodePredictedCells(Reader* r, const std::vector<VoxelKey>& keys, const std::vector<core::VoxelStats>& pred,
                            double res, std::vector<core::KeyedStats>* out) {
  float off_step = 0, cov_step = 0;
  double off_scale = 0;
  if (!r->Get(&off_step) || !r->Get(&cov_step) || !OffsetScale(off_step, res, &off_scale) || !std::isfinite(cov_step) ||
      !(cov_step >= 1e-4f) || !(cov_step <= 1.0f)) {
    return Status::DataLoss("compact layer: invalid residual steps");
  }
  std::string_view d;
  r->GetBytes(r->remaining(), &d);
  HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<draco::PointCloud> pc, DecodeDraco(d, static_cast<uint32_t>(keys.size())));
  std::vector<const draco::PointAttribute*> a;
  if (!Attributes(*pc, {{kAttResOffset, 3}, {kAttResCov, 6}, {kAttResCount, 1}}, &a)) {
    return Status::DataLoss("compact layer: missing or malformed residual attributes");
  }
  for (uint32_t i = 0; i < keys.size(); ++i) {
    const draco::PointIndex pi(i);
    PredInts q;
    if (!a[0]->ConvertValue<int32_t, 3>(a[0]->mapped_index(pi), q.off) ||
        !a[1]->ConvertValue<int32_t, 6>(a[1]->mapped_index(pi), q.cov) ||
        !a[2]->ConvertValue<int32_t, 1>(a[2]->mapped_index(pi), &q.count)) {
      return Status::DataLoss("compact layer: unreadable residual values");
    }
    core::VoxelStats s;
    if (!ReconstructPredicted(q, MakePrediction(pred[i], res), off_scale, double(cov_step), res, &s)) {
      return Status::DataLoss("compact layer: residual out of range");
    }
    out->push_back({keys[i], s});
  }
  return Status::Ok();
}

// A compact layer block, parsed up to its cells (keys decoded).
struct ParsedLayer {
  Reader rest{std::string_view()};  // positioned after the keys
  uint8_t mode = kLayerPlain;
  uint8_t source = 0;
  int ratio = 0;  // of a predicted layer's resolution to its source's
  std::vector<VoxelKey> keys;
};

// Parses one block's mode and keys. `parsed` holds the layers parsed so far: a layer coded under
// another's keys comes after it (keys are parsed coarsest first).
Status ParseCompactLayer(std::string_view block, uint16_t version, const std::vector<double>& res, size_t layer,
                         uint32_t expected, const core::Tile& tile,
                         const std::vector<std::optional<ParsedLayer>>& parsed, ParsedLayer* out) {
  Reader r(block);
  uint8_t key_mode = kKeysLinear;
  if (version >= 2) {
    if (!r.Get(&out->mode) || out->mode > kLayerPredicted) return Status::DataLoss("compact layer: unknown layer mode");
    if (out->mode == kLayerPredicted &&
        (!r.Get(&out->source) || PredictionSource(res, layer, &out->ratio) != int(out->source))) {
      return Status::DataLoss("compact layer: invalid prediction source layer");
    }
    if (!r.Get(&key_mode) || key_mode > kKeysMasked) return Status::DataLoss("compact layer: unknown key mode");
  }
  if (key_mode == kKeysMasked) {
    uint8_t kp = 0;
    if (!r.Get(&kp) || KeyParent(res, layer, true) != int(kp) || !parsed[kp]) {
      return Status::DataLoss("compact layer: invalid key parent layer");
    }
    HDMAP_RETURN_IF_ERROR(DecodeChildMasks(&r, expected, parsed[kp]->keys, &out->keys));
  } else {
    HDMAP_RETURN_IF_ERROR(DecodeKeys(&r, expected, res[layer], tile, &out->keys));
  }
  if (expected == 0 && (r.remaining() != 0 || out->mode != kLayerPlain)) {
    return Status::DataLoss("compact layer: bytes after an empty layer");
  }
  out->rest = r;
  return Status::Ok();
}

// Decodes a parsed layer's cells into `out` (sorted by key). `decoded` holds the layers decoded so
// far (a predicted layer's source is finer, and layers are decoded finest first).
Status DecodeCompactCells(ParsedLayer& p, uint16_t version, const std::vector<double>& res, size_t layer,
                          const std::vector<std::optional<std::vector<core::KeyedStats>>>& decoded,
                          std::vector<core::KeyedStats>* out) {
  if (p.keys.empty()) return Status::Ok();
  out->reserve(p.keys.size());
  const auto n = static_cast<uint32_t>(p.keys.size());
  if (version < 2) {
    std::string_view d;
    p.rest.GetBytes(p.rest.remaining(), &d);
    HDMAP_ASSIGN_OR_RETURN(std::unique_ptr<draco::PointCloud> pc, DecodeDraco(d, n));
    return DecodePlainCellsV1(*pc, p.keys, res[layer], out);
  }
  if (p.mode == kLayerPlain) return DecodePlainCells(&p.rest, p.keys, res[layer], out);
  if (!decoded[p.source]) return Status::DataLoss("compact layer: prediction source not decoded");
  return DecodePredictedCells(
      &p.rest, p.keys, PredictCoarse(p.keys, *decoded[p.source], res[p.source], res[layer], p.ratio), res[layer], out);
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
  if (cc.min_count < 2) return Status::InvalidArgument("compact: min_count must be ≥ 2 (a covariance needs 2 points)");
  if (!(cc.coarse_cov_step >= 1e-4 && cc.coarse_cov_step <= 1.0)) {
    return Status::InvalidArgument("compact: coarse_cov_step must be in [1e-4, 1]");
  }

  const std::vector<double>& res = cfg.ndt_resolutions;
  std::vector<std::vector<core::KeyedStats>> sent(res.size());
  if (o.profile == Profile::kCompact) {
    for (size_t li = 0; li < res.size(); ++li) sent[li] = SentCells(tile, li, cc.min_count);
  }
  // Each compact layer as the decoder will rebuild it (coarser layers are predicted from these).
  std::vector<std::vector<core::KeyedStats>> views(res.size());
  std::vector<size_t> order(res.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return res[a] < res[b]; });
  std::vector<std::string> compact_blocks(res.size());
  if (o.profile == Profile::kCompact) {
    for (size_t li : order) {  // finest first, as decoded
      HDMAP_ASSIGN_OR_RETURN(compact_blocks[li],
                             EncodeCompactLayer(sent, res, li, tile.key(), cfg.tile_size, cc, &views));
    }
  }
  std::vector<std::string> blocks;
  std::vector<LayerInfo> layers;
  for (size_t li = 0; li < res.size(); ++li) {
    LayerInfo info{res[li], 0, 0};
    if (o.profile == Profile::kExact) {
      const auto cells = tile.SortedCells(li);
      blocks.push_back(EncodeExactLayer(cells));
      info.cells = static_cast<uint32_t>(cells.size());
    } else {
      info.cells = static_cast<uint32_t>(sent[li].size());
      blocks.push_back(std::move(compact_blocks[li]));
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
  h.Put<uint8_t>(0);   // flags
  h.Put<uint32_t>(0);  // header size, patched below
  h.Put<int32_t>(tile.key().ix);
  h.Put<int32_t>(tile.key().iy);
  h.Put<double>(cfg.tile_size);
  h.Put<uint16_t>(static_cast<uint16_t>(o.map_id.size()));
  h.PutBytes(o.map_id);
  h.Put<uint8_t>(static_cast<uint8_t>(layers.size()));
  for (const auto& l : layers) {
    h.Put<double>(l.resolution_m);
    h.Put<uint32_t>(l.cells);
    h.Put<uint32_t>(l.bytes);
  }
  h.Put<double>(ev.resolution_m);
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
  if (h.format_version < kMinFormatVersion || h.format_version > kFormatVersion) {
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
    if (!r.Get(&l->resolution_m) || !r.Get(&l->cells) || !r.Get(&l->bytes)) return false;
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
    if (!std::isfinite(l.resolution_m) || !(l.resolution_m > 0.0) || l.resolution_m > h.tile_size) {
      return Corrupt("invalid layer resolution");
    }
    if (l.cells > o.max_cells_per_layer) return Status::InvalidArgument("tile blob: layer cell count over the limit");
    if (h.profile == Profile::kExact && uint64_t(l.cells) * kExactCellBytes != l.bytes) {
      return Corrupt("exact layer size does not match its cell count");
    }
  }
  if (!std::isfinite(h.evidence.resolution_m) || !(h.evidence.resolution_m > 0.0))
    return Corrupt("invalid evidence resolution");
  if (h.evidence.cells > o.max_cells_per_layer)
    return Status::InvalidArgument("tile blob: evidence count over the limit");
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
  for (const auto& l : h.layers) tc.ndt_resolutions.push_back(l.resolution_m);
  tc.evidence_resolution = h.evidence.resolution_m;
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
  for (const auto& l : h.layers) tc.ndt_resolutions.push_back(l.resolution_m);
  tc.evidence_resolution = h.evidence.resolution_m;
  core::Tile tile(h.key, tc);
  Reader r(payload);
  std::vector<std::string_view> layer_blocks(h.layers.size());
  for (size_t li = 0; li < h.layers.size(); ++li) r.GetBytes(h.layers[li].bytes, &layer_blocks[li]);  // sizes checked
  if (h.profile == Profile::kCompact) {
    // Finest first: a predicted layer's source is finer than it.
    std::vector<size_t> order(h.layers.size());
    for (size_t i = 0; i < order.size(); ++i) order[i] = i;
    std::stable_sort(order.begin(), order.end(),
                     [&](size_t a, size_t b) { return tc.ndt_resolutions[a] < tc.ndt_resolutions[b]; });
    // Keys coarsest first (a layer's keys may be coded under the coarser one's), cells finest first.
    std::vector<std::optional<ParsedLayer>> parsed(h.layers.size());
    for (auto it = order.rbegin(); it != order.rend(); ++it) {
      ParsedLayer p;
      HDMAP_RETURN_IF_ERROR(ParseCompactLayer(layer_blocks[*it], h.format_version, tc.ndt_resolutions, *it,
                                              h.layers[*it].cells, tile, parsed, &p));
      parsed[*it] = std::move(p);
    }
    std::vector<std::optional<std::vector<core::KeyedStats>>> decoded(h.layers.size());
    for (size_t li : order) {
      std::vector<core::KeyedStats> cells;
      HDMAP_RETURN_IF_ERROR(DecodeCompactCells(*parsed[li], h.format_version, tc.ndt_resolutions, li, decoded, &cells));
      if (!tile.AddStats(li, cells).ok()) return Status::DataLoss("compact layer: voxel outside the tile");
      decoded[li] = std::move(cells);
    }
  }
  for (size_t li = 0; li < h.layers.size(); ++li) {
    const std::string_view block = layer_blocks[li];
    if (h.profile == Profile::kExact) {
      Reader b(block);
      VoxelKey prev = VoxelKey::Zero();
      std::vector<core::KeyedStats> cells;
      cells.reserve(h.layers[li].cells);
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
        cells.push_back({key, s});
      }
      if (!tile.AddStats(li, cells).ok()) return Corrupt("voxel outside the tile");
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
