#include "hdmap/workers/region_payload.hpp"

#include <cstring>

namespace hdmap::workers {
namespace {

constexpr char kMagic[] = "HDRGN1";
constexpr size_t kMagicLen = 6;
constexpr uint32_t kMaxItems = 1u << 24;

class Writer {
 public:
  void U8(uint8_t v) { out_.push_back(static_cast<char>(v)); }
  void U32(uint32_t v) { Raw(&v, 4); }
  void I32(int32_t v) { Raw(&v, 4); }
  void I64(int64_t v) { Raw(&v, 8); }
  void U64(uint64_t v) { Raw(&v, 8); }
  void F64(double v) { Raw(&v, 8); }
  void Str(const std::string& s) {
    U32(static_cast<uint32_t>(s.size()));
    out_.append(s);
  }
  std::string& out() { return out_; }

 private:
  void Raw(const void* p, size_t n) { out_.append(static_cast<const char*>(p), n); }  // little-endian hosts
  std::string out_;
};

class Reader {
 public:
  explicit Reader(std::string_view b) : b_(b) {}
  bool U8(uint8_t* v) { return Raw(v, 1); }
  bool U32(uint32_t* v) { return Raw(v, 4); }
  bool I32(int32_t* v) { return Raw(v, 4); }
  bool I64(int64_t* v) { return Raw(v, 8); }
  bool U64(uint64_t* v) { return Raw(v, 8); }
  bool F64(double* v) { return Raw(v, 8); }
  bool Str(std::string* s) {
    uint32_t n = 0;
    if (!U32(&n) || n > b_.size() - pos_) return false;
    s->assign(b_.substr(pos_, n));
    pos_ += n;
    return true;
  }
  bool Count(uint32_t* n, size_t min_item_bytes) {
    return U32(n) && *n <= kMaxItems && static_cast<uint64_t>(*n) * min_item_bytes <= b_.size() - pos_;
  }
  bool done() const { return pos_ == b_.size(); }

 private:
  bool Raw(void* p, size_t n) {
    if (n > b_.size() - pos_) return false;
    std::memcpy(p, b_.data() + pos_, n);
    pos_ += n;
    return true;
  }
  std::string_view b_;
  size_t pos_ = 0;
};

}  // namespace

std::string EncodeRegionPayload(const RegionPayload& p) {
  Writer w;
  w.out().append(kMagic, kMagicLen);
  const core::TrackedRegion& r = p.region;
  w.U64(r.id);
  w.U8(static_cast<uint8_t>(r.type));
  w.U8(static_cast<uint8_t>(r.status));
  w.U8(p.applied ? 1 : 0);
  for (int i = 0; i < 3; ++i) w.F64(r.bbox_min[i]);
  for (int i = 0; i < 3; ++i) w.F64(r.bbox_max[i]);
  w.U32(r.cells_added), w.U32(r.cells_removed), w.U32(r.cells_changed);
  w.F64(r.confidence);
  w.I64(r.first_seen_ns), w.I64(r.last_seen_ns);
  w.U32(static_cast<uint32_t>(r.cells.size()));
  for (const auto& c : r.cells) {
    w.I32(c.key.x()), w.I32(c.key.y()), w.I32(c.key.z());
    w.U32(c.logs);
  }
  w.U32(static_cast<uint32_t>(r.supporting_logs.size()));
  for (const auto& s : r.supporting_logs) w.Str(s);
  w.U32(static_cast<uint32_t>(r.contradicting_logs.size()));
  for (const auto& s : r.contradicting_logs) w.Str(s);
  w.U32(static_cast<uint32_t>(p.held_tiles.size()));
  for (const auto& [k, blob] : p.held_tiles) {
    w.I32(k.ix), w.I32(k.iy);
    w.Str(blob);
  }
  return std::move(w.out());
}

Result<RegionPayload> DecodeRegionPayload(std::string_view bytes) {
  const Status bad = Status::DataLoss("change region payload is corrupt or truncated");
  if (bytes.size() < kMagicLen || bytes.substr(0, kMagicLen) != std::string_view(kMagic, kMagicLen)) {
    return Status::DataLoss("change region payload: unknown format");
  }
  Reader rd(bytes.substr(kMagicLen));
  RegionPayload p;
  core::TrackedRegion& r = p.region;
  uint8_t type = 0, status = 0, applied = 0;
  bool ok = rd.U64(&r.id) && rd.U8(&type) && rd.U8(&status) && rd.U8(&applied);
  for (int i = 0; ok && i < 3; ++i) ok = rd.F64(&r.bbox_min[i]);
  for (int i = 0; ok && i < 3; ++i) ok = rd.F64(&r.bbox_max[i]);
  ok = ok && rd.U32(&r.cells_added) && rd.U32(&r.cells_removed) && rd.U32(&r.cells_changed) && rd.F64(&r.confidence) &&
       rd.I64(&r.first_seen_ns) && rd.I64(&r.last_seen_ns);
  if (!ok || type > 3 || status > 2 || applied > 1) return bad;
  r.type = static_cast<core::ChangeType>(type);
  r.status = static_cast<core::RegionStatus>(status);
  p.applied = applied == 1;
  uint32_t n = 0;
  if (!rd.Count(&n, 16)) return bad;
  r.cells.resize(n);
  for (auto& c : r.cells) {
    int32_t x = 0, y = 0, z = 0;
    if (!(rd.I32(&x) && rd.I32(&y) && rd.I32(&z) && rd.U32(&c.logs))) return bad;
    c.key = core::VoxelKey(x, y, z);
  }
  for (auto* logs : {&r.supporting_logs, &r.contradicting_logs}) {
    if (!rd.Count(&n, 4)) return bad;
    logs->resize(n);
    for (auto& s : *logs) {
      if (!rd.Str(&s)) return bad;
    }
  }
  if (!rd.Count(&n, 12)) return bad;
  for (uint32_t i = 0; i < n; ++i) {
    core::TileKey k;
    std::string blob;
    if (!(rd.I32(&k.ix) && rd.I32(&k.iy) && rd.Str(&blob))) return bad;
    p.held_tiles[k] = std::move(blob);
  }
  if (!rd.done()) return bad;
  return p;
}

}  // namespace hdmap::workers
