#include "hdmap/core/change/change_accumulator.hpp"

#include <openvdb/openvdb.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <set>

#include "../common/parallel_chunks.hpp"
#include "../common/surface_gaussian.hpp"
#include "hdmap/core/geometry/ray_traversal.hpp"

namespace hdmap::core {
namespace {

constexpr size_t kPointChunk = 2048;
constexpr size_t kRayChunk = 512;

openvdb::Coord ToCoord(const VoxelKey& k) { return openvdb::Coord(k.x(), k.y(), k.z()); }
bool InRange01(double v) { return v >= 0.0 && v <= 1.0; }

// The map's evidence layer knows a cell as surface: hit by the mapping drives, and not seen
// through more often than hit.
bool EvidenceSurface(uint32_t hits, uint32_t misses) { return hits > 0 && hits >= misses; }
bool Positive(double v) { return v > 0.0 && std::isfinite(v); }

double MaxSigma(const Mat3& block) {
  const Mat3 sym = 0.5 * (block + block.transpose());
  const double mx = internal::Eigen3(sym).eigenvalues().maxCoeff();
  return std::isfinite(mx) ? std::sqrt(std::max(0.0, mx)) : std::numeric_limits<double>::infinity();
}

}  // namespace

const char* ChangeTypeName(ChangeType t) {
  switch (t) {
    case ChangeType::kNone:
      return "none";
    case ChangeType::kAdded:
      return "added";
    case ChangeType::kRemoved:
      return "removed";
    case ChangeType::kChanged:
      return "changed";
  }
  return "unknown";
}

const char* FrameGateName(FrameGate g) {
  switch (g) {
    case FrameGate::kUsed:
      return "used";
    case FrameGate::kNotConverged:
      return "not_converged";
    case FrameGate::kDegenerate:
      return "degenerate";
    case FrameGate::kPositionUncertain:
      return "position_uncertain";
    case FrameGate::kRotationUncertain:
      return "rotation_uncertain";
    case FrameGate::kLowNvtl:
      return "low_nvtl";
    case FrameGate::kInconsistent:
      return "inconsistent";
  }
  return "unknown";
}

FrameQuality FrameQualityFromAlignment(const Alignment& a) {
  FrameQuality q;
  q.converged = a.converged;
  q.degenerate = a.degenerate;
  q.covariance = a.covariance;
  q.nvtl = a.nvtl;
  return q;
}

Status ChangeConfig::Validate() const {
  if (!Positive(resolution_m)) return Status::InvalidArgument("change: resolution_m must be > 0");
  if (!(min_range_m >= 0.0) || !Positive(max_range_m) || !(min_range_m < max_range_m)) {
    return Status::InvalidArgument("change: need 0 <= min_range_m < max_range_m");
  }
  if (map_min_points < 3) return Status::InvalidArgument("change: map_min_points must be >= 3");
  if (!(eigenvalue_floor_ratio > 0.0 && eigenvalue_floor_ratio <= 1.0)) {
    return Status::InvalidArgument("change: eigenvalue_floor_ratio must be in (0, 1]");
  }
  for (double v : {sigma_floor_m, occupancy_sigma, explain_sigma, crossing_sigma}) {
    if (!Positive(v)) return Status::InvalidArgument("change: sigmas must be > 0");
  }
  if (!(coverage_radius_m >= 0.0) || !std::isfinite(coverage_radius_m)) {
    return Status::InvalidArgument("change: coverage_radius_m must be >= 0");
  }
  if (!(min_incidence_deg >= 0.0 && min_incidence_deg < 90.0)) {
    return Status::InvalidArgument("change: min_incidence_deg must be in [0, 90)");
  }
  if (!(surface_margin_m >= 0.0) || !(max_grazing_skip_m >= 0.0) || !std::isfinite(max_grazing_skip_m)) {
    return Status::InvalidArgument("change: surface_margin_m and max_grazing_skip_m must be >= 0");
  }
  if (!(hit_clearance_m >= 0.0 && hit_clearance_m <= 10.0)) {
    return Status::InvalidArgument("change: hit_clearance_m must be in [0, 10]");
  }
  if (!Positive(max_position_sigma_m) || !Positive(max_rotation_sigma_rad)) {
    return Status::InvalidArgument("change: max_position_sigma_m and max_rotation_sigma_rad must be > 0");
  }
  if (!(min_nvtl >= 0.0) || !InRange01(min_explained_ratio)) {
    return Status::InvalidArgument("change: min_nvtl must be >= 0 and min_explained_ratio in [0, 1]");
  }
  if (!(min_support_looks > 0.0) || min_support_frames < 1) {
    return Status::InvalidArgument("change: min_support_looks must be > 0 and min_support_frames >= 1");
  }
  if (!(grow_min_looks >= 0.0)) return Status::InvalidArgument("change: grow_min_looks must be >= 0");
  if (!(look_spacing_m > 0.0) || !(min_looks_per_frame >= 0.0) || !(max_looks_per_frame >= min_looks_per_frame)) {
    return Status::InvalidArgument(
        "change: look_spacing_m must be > 0 and 0 <= min_looks_per_frame <= max_looks_per_frame");
  }
  if (!InRange01(added_min_ratio) || !InRange01(removed_min_ratio) || !InRange01(removed_max_prior_miss_ratio) ||
      !InRange01(mixed_max_map_miss_ratio) || !InRange01(grow_ratio_factor) || !InRange01(disagree_min_ratio)) {
    return Status::InvalidArgument("change: ratios must be in [0, 1]");
  }
  if (!(disagree_margin_m >= 0.0 && disagree_margin_m <= 10.0)) {
    return Status::InvalidArgument("change: disagree_margin_m must be in [0, 10]");
  }

  if (!(changed_normal_angle_deg > 0.0 && changed_normal_angle_deg <= 90.0)) {
    return Status::InvalidArgument("change: changed_normal_angle_deg must be in (0, 90]");
  }
  if (!(pole_max_tilt_deg >= 0.0 && pole_max_tilt_deg <= 90.0)) {
    return Status::InvalidArgument("change: pole_max_tilt_deg must be in [0, 90]");
  }
  if (!InRange01(plane_thin_ratio) || !InRange01(pole_thin_ratio)) {
    return Status::InvalidArgument("change: plane_thin_ratio and pole_thin_ratio must be in [0, 1]");
  }
  if (changed_min_points < 3) return Status::InvalidArgument("change: changed_min_points must be >= 3");
  if (!(mixed_max_range_m > 0.0)) return Status::InvalidArgument("change: mixed_max_range_m must be > 0");
  if (num_threads < 0) return Status::InvalidArgument("change: num_threads must be >= 0");
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// ChangeMask

ChangeMask::ChangeMask(double resolution, double tile_size, std::vector<ChangeCell> cells, ChangeMaskStats stats)
    : resolution_(resolution),
      tile_size_(tile_size),
      cells_(std::make_shared<const std::vector<ChangeCell>>(std::move(cells))),
      stats_(stats) {}

std::vector<ChangeCell> ChangeMask::Changes() const {
  std::vector<ChangeCell> out;
  for (const ChangeCell& c : *cells_)
    if (c.type != ChangeType::kNone) out.push_back(c);
  return out;
}

const ChangeCell* ChangeMask::Find(const VoxelKey& key) const {
  auto it = std::lower_bound(cells_->begin(), cells_->end(), key,
                             [](const ChangeCell& c, const VoxelKey& k) { return VoxelKeyLess(c.key, k); });
  return it != cells_->end() && it->key == key ? &*it : nullptr;
}

std::vector<KeyedEvidence> ChangeMask::EvidenceDelta() const {
  std::vector<KeyedEvidence> out;
  out.reserve(cells_->size());
  for (const ChangeCell& c : *cells_) {
    if (c.hit_frames == 0 && c.crossed_frames == 0) continue;
    KeyedEvidence e;
    e.key = c.key;
    e.cell.hits = c.hit_frames;
    e.cell.misses = c.crossed_frames;
    e.cell.last_observed_ns = c.last_observed_ns;
    out.push_back(e);
  }
  return out;
}

std::vector<double> FrameLooks(const std::vector<Vec3>& pos, const ChangeConfig& cfg) {
  std::vector<double> out(pos.size(), 1.0);
  if (pos.size() < 2) return out;
  for (size_t i = 0; i < pos.size(); ++i) {
    const double before = i > 0 ? (pos[i] - pos[i - 1]).norm() : 0.0;
    const double after = i + 1 < pos.size() ? (pos[i + 1] - pos[i]).norm() : 0.0;
    const double travel = i == 0 ? after : i + 1 == pos.size() ? before : 0.5 * (before + after);
    const double looks = travel / cfg.look_spacing_m;
    out[i] = std::isfinite(looks) ? std::clamp(looks, cfg.min_looks_per_frame, cfg.max_looks_per_frame)
                                  : cfg.min_looks_per_frame;
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// ChangeAccumulator

struct ChangeAccumulator::Impl {
  struct MapGauss {
    VoxelKey key;                  // NDT voxel
    internal::PackedSurface surf;  // relative to the NDT voxel's centre; invalid: too few points (unknown)
    // Removable surface: a plane (λmin ≤ plane_thin_ratio·λmid) or a near-vertical pole (λmid ≤
    // pole_thin_ratio·λmax, axis within pole_max_tilt of vertical). Not mixtures of surfaces.
    bool removable = false;
    VoxelStats log_stats;  // this log's static points in the voxel (relative to its centre)
    uint32_t log_frames = 0, last_log_frame = 0, last_explained_frame = 0;
    double log_looks = 0.0;
  };
  struct Cell {
    VoxelKey key;
    int32_t gauss = -1;  // the Gaussian of the NDT voxel holding the cell, or -1
    uint8_t map_surface = 0;
    uint32_t map_hits = 0, map_misses = 0;  // the map's evidence layer (earlier logs)
    uint32_t hit_frames = 0, unexplained_frames = 0, crossed_frames = 0;
    uint32_t last_hit_frame = 0, last_ray_frame = 0;  // frame ids start at 1
    uint32_t last_disoccluded_frame = 0;              // its ray crossed map surface before it
    uint32_t disoccluded_frames = 0;                  // unexplained frames not counted: new visibility
    double hit_looks = 0.0, unexplained_looks = 0.0, crossed_looks = 0.0, disoccluded_looks = 0.0;
    uint32_t last_occupied_frame = 0;                  // the frame had dynamic-labelled points in it
    uint32_t frame_points = 0, frame_unexplained = 0;  // scratch of the current frame
    Vec3 frame_sum = Vec3::Zero();                     // scratch: sum of the frame's points in the cell
    int64_t first_support_ns = 0, last_support_ns = 0, last_observed_ns = 0;
  };
  enum Outcome : uint8_t { kSkip = 0, kExplained, kUnexplained, kUnknown };
  // The logs that built the map saw through the cell in more than removed_max_prior_miss_ratio
  // of their observations: its Gaussian is no solid surface (traffic merged into the map, a
  // mixture that rays pass). It is never removed, and it hid nothing behind it.
  bool SeenThroughBefore(const Cell& c) const {
    const uint32_t prior = c.map_hits + c.map_misses;
    return prior > 0 && c.map_misses > config.removed_max_prior_miss_ratio * prior;
  }

  ChangeConfig config;
  internal::SurfaceParams surface_params;
  bool have_layout = false;
  double tile_size = 64.0, ndt_res = 1.0;
  int sub = 2;  // evidence cells per NDT voxel edge
  size_t layer = 0;
  std::vector<double> layer_resolutions;
  std::set<TileKey> tiles;
  openvdb::Int32Grid::Ptr gauss_index = openvdb::Int32Grid::create(-1);
  openvdb::Int32Grid::Ptr cell_index = openvdb::Int32Grid::create(-1);
  openvdb::Int32Grid::Ptr coverage = openvdb::Int32Grid::create(0);  // columns (z = 0) the map covers
  std::vector<MapGauss> gauss;
  std::vector<Cell> cells;
  uint32_t frame_id = 0;
  ChangeMaskStats stats;
  // Scratch reused across frames.
  Points ray_points;
  std::vector<ScanRay> rays;
  RayScratch ray_scratch;
  std::vector<uint8_t> outcome;
  std::vector<int32_t> explainer;

  VoxelKey NdtKey(const Vec3& p) const { return KeyOfPoint(p, ndt_res); }
  Vec3 NdtCentre(const VoxelKey& k) const { return VoxelCentre(k, ndt_res); }

  int32_t CellAt(openvdb::Int32Grid::Accessor& acc, const VoxelKey& k) {
    const openvdb::Coord c = ToCoord(k);
    int32_t i = acc.getValue(c);
    if (i < 0) {
      i = static_cast<int32_t>(cells.size());
      acc.setValue(c, i);
      Cell cell;
      cell.key = k;
      // The Gaussian of the NDT voxel holding this cell (voxels nest: sub cells per edge).
      const VoxelKey nk(static_cast<int>(std::floor(static_cast<double>(k.x()) / sub)),
                        static_cast<int>(std::floor(static_cast<double>(k.y()) / sub)),
                        static_cast<int>(std::floor(static_cast<double>(k.z()) / sub)));
      cell.gauss = gauss_index->tree().getValue(ToCoord(nk));
      cells.push_back(cell);
    }
    return i;
  }

  bool Loaded(const Vec3& p, TileKey* cache_key, bool* cache_loaded) const {
    const TileKey k = TileGrid(tile_size).KeyOf(p);
    if (!(k == *cache_key)) {
      *cache_key = k;
      *cache_loaded = tiles.count(k) > 0;
    }
    return *cache_loaded;
  }

  // --- the parts of AddFrame, in order ---
  // The registration gate the frame fails, or kUsed.
  FrameGate RegistrationGate(const FrameQuality& q) const;
  // A point within range, inside a loaded tile; `ck` its evidence cell.
  bool Usable(const Vec3& p, const Vec3& origin, VoxelKey* ck, TileKey* tk, bool* loaded) const;
  // 1. Point tests (parallel, read-only): explained by the map, unexplained, or unknown (`outcome`,
  //    `explainer`).
  void TestPoints(const Points& pts, const Vec3& origin);
  // 2. Hits (sequential, point order): per cell this frame's points and unexplained points; the
  //    log's statistics per map Gaussian; the Gaussians this frame confirmed. Returns the cells hit.
  std::vector<int32_t> CountHits(const Points& pts, double looks, int64_t stamp_ns);
  // 2b. Dynamic-labelled points: their cells were occupied in this frame, and the map surfaces
  //     they lie on were seen.
  void MarkDynamic(const Points& dynamic_points, const Vec3& origin, FrameChangeStats* st);
  // 3. Rays (parallel, read-only): per chunk of rays, the cells whose map surface this frame saw
  //    through (`crossed`) and the end cells of rays that crossed map surface (`disoccluded`).
  void TraceRays(const Points& pts, const Vec3& origin, FrameChangeStats* st,
                 std::vector<std::vector<int32_t>>* crossed, std::vector<std::vector<int32_t>>* disoccluded);
  // 4. The frame's verdict per cell: unexplained hits (unless new visibility) and crossings.
  void Tally(const std::vector<int32_t>& touched, const std::vector<std::vector<int32_t>>& crossed,
             const std::vector<std::vector<int32_t>>& disoccluded, double looks, int64_t stamp_ns,
             FrameChangeStats* st);
};

ChangeAccumulator::ChangeAccumulator(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ChangeAccumulator::~ChangeAccumulator() = default;
ChangeAccumulator::ChangeAccumulator(ChangeAccumulator&&) noexcept = default;
ChangeAccumulator& ChangeAccumulator::operator=(ChangeAccumulator&&) noexcept = default;

Result<ChangeAccumulator> ChangeAccumulator::Create(const ChangeConfig& config) {
  HDMAP_RETURN_IF_ERROR(config.Validate());
  openvdb::initialize();
  auto impl = std::make_unique<Impl>();
  impl->config = config;
  impl->surface_params.eigenvalue_floor_ratio = config.eigenvalue_floor_ratio;
  impl->surface_params.sigma_floor_m = config.sigma_floor_m;
  impl->surface_params.min_gaussian_points = config.map_min_points;
  impl->surface_params.planar_ratio = 0.1;
  return ChangeAccumulator(std::move(impl));
}

const ChangeConfig& ChangeAccumulator::config() const { return impl_->config; }
bool ChangeAccumulator::HasTile(TileKey key) const { return impl_->tiles.count(key) > 0; }

size_t ChangeAccumulator::MemoryBytes() const {
  const Impl& m = *impl_;
  return static_cast<size_t>(m.gauss_index->memUsage() + m.cell_index->memUsage() + m.coverage->memUsage()) +
         m.gauss.capacity() * sizeof(Impl::MapGauss) + m.cells.capacity() * sizeof(Impl::Cell);
}

Status ChangeAccumulator::AddMapTile(const Tile& tile) {
  Impl& m = *impl_;
  const ChangeConfig& cfg = m.config;
  const TileConfig& tc = tile.config();
  if (std::abs(tc.evidence_resolution - cfg.resolution_m) > 1e-9) {
    return Status::InvalidArgument("change: tile evidence resolution " + std::to_string(tc.evidence_resolution) +
                                   " differs from the change resolution " + std::to_string(cfg.resolution_m));
  }
  if (tc.ndt_resolutions.empty()) return Status::InvalidArgument("change: tile has no NDT layer");
  const size_t layer = cfg.ndt_layer < 0 ? tc.ndt_resolutions.size() - 1 : static_cast<size_t>(cfg.ndt_layer);
  if (layer >= tc.ndt_resolutions.size())
    return Status::InvalidArgument("change: tile has no NDT layer " + std::to_string(layer));
  if (!m.have_layout) {
    const double ratio = tc.ndt_resolutions[layer] / cfg.resolution_m;
    if (std::abs(ratio - std::round(ratio)) > 1e-9 || std::round(ratio) < 1) {
      return Status::InvalidArgument("change: the NDT resolution must be a multiple of the evidence resolution");
    }
    m.sub = static_cast<int>(std::round(ratio));
    m.ndt_res = tc.ndt_resolutions[layer];
    m.tile_size = tc.tile_size;
    m.layer = layer;
    m.layer_resolutions = tc.ndt_resolutions;
    m.have_layout = true;
  } else if (tc.tile_size != m.tile_size || tc.ndt_resolutions != m.layer_resolutions) {
    return Status::InvalidArgument("change: tiles disagree on tile size or NDT layers");
  }
  if (m.tiles.count(tile.key())) return Status::AlreadyExists("change: tile added twice");
  m.tiles.insert(tile.key());

  const double res = cfg.resolution_m;
  auto gacc = m.gauss_index->getAccessor();
  auto cacc = m.cell_index->getAccessor();
  auto cov_acc = m.coverage->getAccessor();
  const int reach = static_cast<int>(std::ceil(cfg.coverage_radius_m / m.ndt_res));
  auto cover = [&](const VoxelKey& nk) {
    for (int dx = -reach; dx <= reach; ++dx)
      for (int dy = -reach; dy <= reach; ++dy) {
        if (std::hypot(dx, dy) * m.ndt_res > cfg.coverage_radius_m + 1e-9) continue;
        cov_acc.setValue(openvdb::Coord(nk.x() + dx, nk.y() + dy, 0), 1);
      }
  };
  const double occ_sq = cfg.occupancy_sigma * cfg.occupancy_sigma;
  for (const KeyedStats& ks : tile.SortedCells(layer)) {
    if (ks.stats.count == 0) continue;
    Impl::MapGauss g;
    g.key = ks.key;
    if (ks.stats.count >= cfg.map_min_points) {
      g.surf = internal::MakeSurface(ks.stats, m.surface_params);
      const auto es = internal::Eigen3(ks.stats.Covariance());
      const Vec3 ev = es.eigenvalues();
      const bool planar = ev[2] > 0.0 && ev[0] <= cfg.plane_thin_ratio * ev[1];
      const bool pole = ev[2] > 0.0 && ev[1] <= cfg.pole_thin_ratio * ev[2] &&
                        std::abs(es.eigenvectors().col(2).z()) >= std::cos(cfg.pole_max_tilt_deg * M_PI / 180.0);
      g.removable = planar || pole;
    }
    const int32_t gi = static_cast<int32_t>(m.gauss.size());
    gacc.setValue(ToCoord(ks.key), gi);
    m.gauss.push_back(g);
    if (!g.surf.valid) continue;
    cover(ks.key);
    // The evidence cells the Gaussian's ellipsoid reaches into hold map surface.
    const Vec3 centre = m.NdtCentre(ks.key);
    const Vec3 mean = centre + g.surf.Mean();
    const Mat3 a = g.surf.A();
    for (int dx = 0; dx < m.sub; ++dx)
      for (int dy = 0; dy < m.sub; ++dy)
        for (int dz = 0; dz < m.sub; ++dz) {
          const VoxelKey ck = ks.key * m.sub + VoxelKey(dx, dy, dz);
          const Vec3 lo = ck.cast<double>() * res;
          if (internal::MinMahalanobisSqInBox(mean - lo, a, Vec3::Zero(), Vec3::Constant(res)) > occ_sq) continue;
          const int32_t ci = m.CellAt(cacc, ck);
          m.cells[static_cast<size_t>(ci)].map_surface = 1;
          m.cells[static_cast<size_t>(ci)].gauss = gi;
        }
  }
  for (const KeyedEvidence& e : tile.SortedEvidence()) {
    const int32_t ci = m.CellAt(cacc, e.key);
    Impl::Cell& cell = m.cells[static_cast<size_t>(ci)];
    cell.map_hits = e.cell.hits;
    cell.map_misses = e.cell.misses;
    if (!EvidenceSurface(e.cell.hits, e.cell.misses)) continue;
    cell.map_surface = 1;
    cover(m.NdtKey(VoxelCentre(e.key, res)));
  }
  return Status::Ok();
}

Status ChangeAccumulator::SeedCells(const Points& centres) {
  Impl& m = *impl_;
  if (!m.have_layout) return Status::FailedPrecondition("change: SeedCells before any map tile was added");
  const double res = m.config.resolution_m;
  auto cacc = m.cell_index->getAccessor();
  TileKey tk{INT32_MIN, INT32_MIN};
  bool loaded = false;
  for (const Vec3& p : centres) {
    if (!p.allFinite() || (p / res).cwiseAbs().maxCoeff() > kMaxVoxelKeyMagnitude) continue;
    if (m.Loaded(p, &tk, &loaded)) m.CellAt(cacc, KeyOfPoint(p, res));
  }
  return Status::Ok();
}

Result<FrameChangeStats> ChangeAccumulator::AddFrame(const Points& pts, const Vec3& origin, int64_t stamp_ns,
                                                     const FrameQuality& q, const Points* dynamic_points,
                                                     double looks) {
  Impl& m = *impl_;
  const ChangeConfig& cfg = m.config;
  if (!origin.allFinite()) return Status::InvalidArgument("change: non-finite sensor origin");
  if (!(looks >= 0.0 && looks < 1e6)) return Status::InvalidArgument("change: looks must be finite and >= 0");
  if (!m.have_layout) return Status::FailedPrecondition("change: AddFrame before any map tile was added");
  FrameChangeStats st;
  ++m.stats.frames;
  auto gated = [&](FrameGate g) {
    st.gate = g;
    ++m.stats.frames_by_gate[static_cast<int>(g)];
    return st;
  };
  // Registration gates first: a frame that is hard to localize says nothing about the map.
  if (const FrameGate g = m.RegistrationGate(q); g != FrameGate::kUsed) return gated(g);

  m.TestPoints(pts, origin);
  for (size_t i = 0; i < pts.size(); ++i) {
    if (m.outcome[i] == Impl::kSkip) continue;
    ++st.points;
    st.explained += m.outcome[i] == Impl::kExplained;
    st.unexplained += m.outcome[i] == Impl::kUnexplained;
  }
  const size_t tested = st.explained + st.unexplained;
  st.explained_ratio = tested ? static_cast<double>(st.explained) / static_cast<double>(tested) : 1.0;
  if (tested >= cfg.min_tested_points && st.explained_ratio < cfg.min_explained_ratio) {
    return gated(FrameGate::kInconsistent);
  }
  ++m.frame_id;
  ++m.stats.frames_by_gate[static_cast<int>(FrameGate::kUsed)];

  const std::vector<int32_t> touched = m.CountHits(pts, looks, stamp_ns);
  if (dynamic_points != nullptr) m.MarkDynamic(*dynamic_points, origin, &st);
  std::vector<std::vector<int32_t>> crossed, disoccluded;
  m.TraceRays(pts, origin, &st, &crossed, &disoccluded);
  m.Tally(touched, crossed, disoccluded, looks, stamp_ns, &st);
  return st;
}

FrameGate ChangeAccumulator::Impl::RegistrationGate(const FrameQuality& q) const {
  const ChangeConfig& cfg = config;
  if (cfg.require_converged && !q.converged) return FrameGate::kNotConverged;
  if (cfg.reject_degenerate && q.degenerate) return FrameGate::kDegenerate;
  if (!q.covariance.allFinite() || MaxSigma(q.covariance.topLeftCorner<3, 3>()) > cfg.max_position_sigma_m) {
    return FrameGate::kPositionUncertain;
  }
  if (MaxSigma(q.covariance.bottomRightCorner<3, 3>()) > cfg.max_rotation_sigma_rad)
    return FrameGate::kRotationUncertain;
  if (cfg.min_nvtl > 0.0 && !(q.nvtl >= cfg.min_nvtl)) return FrameGate::kLowNvtl;
  return FrameGate::kUsed;
}

bool ChangeAccumulator::Impl::Usable(const Vec3& p, const Vec3& origin, VoxelKey* ck, TileKey* tk, bool* loaded) const {
  if (!p.allFinite()) return false;
  const double min_sq = config.min_range_m * config.min_range_m, max_sq = config.max_range_m * config.max_range_m;
  const double r2 = (p - origin).squaredNorm();
  if (r2 < min_sq || r2 > max_sq || !CheckedKeyOfPoint(p, config.resolution_m, ck)) return false;
  return Loaded(p, tk, loaded);
}

void ChangeAccumulator::Impl::TestPoints(const Points& pts, const Vec3& origin) {
  const double explain_sq = config.explain_sigma * config.explain_sigma;
  outcome.assign(pts.size(), kSkip);
  explainer.assign(pts.size(), -1);
  const size_t n_pchunks = internal::NumChunks(pts.size(), kPointChunk);
  internal::ForEachChunk(n_pchunks, config.num_threads, [&](size_t ci) {
    auto gacc = gauss_index->getConstAccessor();
    auto cacc = cell_index->getConstAccessor();
    auto cov_acc = coverage->getConstAccessor();
    TileKey tk{INT32_MIN, INT32_MIN};
    bool loaded = false;
    const size_t end = std::min(pts.size(), (ci + 1) * kPointChunk);
    for (size_t i = ci * kPointChunk; i < end; ++i) {
      const Vec3& p = pts[i];
      VoxelKey ck;
      if (!Usable(p, origin, &ck, &tk, &loaded)) continue;
      const VoxelKey nk = NdtKey(p);
      const int32_t own = gacc.getValue(ToCoord(nk));
      double best = explain_sq;
      int32_t best_g = -1;
      auto test = [&](const VoxelKey& k, int32_t gi) {
        if (gi < 0) return;
        const internal::PackedSurface& sf = gauss[static_cast<size_t>(gi)].surf;
        if (!sf.valid) return;
        const double d2 = internal::MahalanobisSq(p - NdtCentre(k) - sf.Mean(), sf.A());
        if (d2 <= best) best = d2, best_g = gi;
      };
      test(nk, own);
      if (best_g < 0) {
        for (int dx = -1; dx <= 1; ++dx)
          for (int dy = -1; dy <= 1; ++dy)
            for (int dz = -1; dz <= 1; ++dz) {
              if (dx == 0 && dy == 0 && dz == 0) continue;
              const VoxelKey k = nk + VoxelKey(dx, dy, dz);
              test(k, gacc.getValue(ToCoord(k)));
            }
      }
      explainer[i] = best_g;
      if (best_g >= 0) {
        outcome[i] = kExplained;
        continue;
      }
      const int32_t cell = cacc.getValue(ToCoord(ck));
      if (cell >= 0 &&
          EvidenceSurface(cells[static_cast<size_t>(cell)].map_hits, cells[static_cast<size_t>(cell)].map_misses)) {
        // The map's evidence layer saw a surface in this very cell: its 1 m Gaussian (if any) may
        // model the voxel's mixture of surfaces too coarsely to reach these points, but they are
        // no new surface.
        outcome[i] = kExplained;
      } else if (own >= 0 && !gauss[static_cast<size_t>(own)].surf.valid) {
        outcome[i] = kUnknown;  // the map has a few points here: too little to judge
      } else if (cov_acc.getValue(openvdb::Coord(nk.x(), nk.y(), 0)) == 0) {
        outcome[i] = kUnknown;  // the map never covered this place: new coverage, not a change
      } else {
        outcome[i] = kUnexplained;
      }
    }
  });
}

std::vector<int32_t> ChangeAccumulator::Impl::CountHits(const Points& pts, double looks, int64_t stamp_ns) {
  const uint32_t f = frame_id;
  const double res = config.resolution_m;
  std::vector<int32_t> touched;
  auto cacc = cell_index->getAccessor();
  auto gacc = gauss_index->getConstAccessor();
  // Work points come voxel-sorted: runs of points share a cell and an NDT voxel.
  VoxelKey last_cell(INT32_MIN, INT32_MIN, INT32_MIN), last_nk = last_cell;
  int32_t ci = -1, gi = -1;
  for (size_t i = 0; i < pts.size(); ++i) {
    if (outcome[i] == kSkip) continue;
    const Vec3& p = pts[i];
    const VoxelKey ck = KeyOfPoint(p, res);
    if (ck != last_cell) ci = CellAt(cacc, ck), last_cell = ck;
    Cell& c = cells[static_cast<size_t>(ci)];
    if (c.last_hit_frame != f) {
      c.last_hit_frame = f;
      c.frame_points = c.frame_unexplained = 0;
      c.frame_sum.setZero();
      touched.push_back(ci);
    }
    ++c.frame_points;
    c.frame_sum += p;
    c.frame_unexplained += outcome[i] == kUnexplained;
    if (explainer[i] >= 0) gauss[static_cast<size_t>(explainer[i])].last_explained_frame = f;
    const VoxelKey nk = NdtKey(p);
    if (nk != last_nk) gi = gacc.getValue(ToCoord(nk)), last_nk = nk;
    if (gi >= 0 && gauss[static_cast<size_t>(gi)].surf.valid) {
      MapGauss& g = gauss[static_cast<size_t>(gi)];
      g.log_stats.Add(p - NdtCentre(nk));
      if (g.last_log_frame != f) {
        g.last_log_frame = f;
        ++g.log_frames;
        g.log_looks += looks;
      }
    }
  }
  for (int32_t t : touched) {
    Cell& c = cells[static_cast<size_t>(t)];
    ++c.hit_frames;
    c.hit_looks += looks;
    c.last_observed_ns = std::max(c.last_observed_ns, stamp_ns);
  }
  return touched;
}

void ChangeAccumulator::Impl::MarkDynamic(const Points& dynamic_points, const Vec3& origin, FrameChangeStats* st) {
  // Dynamic-labelled points are no evidence, but they show that their cells were occupied in
  // this frame and which map surfaces it saw: rays through them cross nothing.
  const uint32_t f = frame_id;
  const double explain_sq = config.explain_sigma * config.explain_sigma;
  auto cacc = cell_index->getConstAccessor();
  auto gacc = gauss_index->getConstAccessor();
  TileKey tk{INT32_MIN, INT32_MIN};
  bool loaded = false;
  for (const Vec3& p : dynamic_points) {
    VoxelKey ck;
    if (!Usable(p, origin, &ck, &tk, &loaded)) continue;
    ++st->dynamic_points;
    const int32_t ci = cacc.getValue(ToCoord(ck));
    if (ci >= 0) cells[static_cast<size_t>(ci)].last_occupied_frame = f;
    const VoxelKey nk = NdtKey(p);
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const VoxelKey k = nk + VoxelKey(dx, dy, dz);
          const int32_t gi = gacc.getValue(ToCoord(k));
          if (gi < 0) continue;
          MapGauss& g = gauss[static_cast<size_t>(gi)];
          if (!g.surf.valid) continue;
          if (internal::MahalanobisSq(p - NdtCentre(k) - g.surf.Mean(), g.surf.A()) <= explain_sq) {
            g.last_explained_frame = f;
          }
        }
  }
}

void ChangeAccumulator::Impl::TraceRays(const Points& pts, const Vec3& origin, FrameChangeStats* st,
                                        std::vector<std::vector<int32_t>>* crossed,
                                        std::vector<std::vector<int32_t>>* disoccluded) {
  const ChangeConfig& cfg = config;
  const uint32_t f = frame_id;
  const double res = cfg.resolution_m;
  ray_points.clear();
  for (size_t i = 0; i < pts.size(); ++i)
    if (outcome[i] != kSkip) ray_points.push_back(pts[i]);
  DownsampleRays(ray_points, origin, {res, cfg.min_range_m, cfg.max_range_m}, &rays, &ray_scratch);
  st->rays = rays.size();
  const size_t n_rchunks = internal::NumChunks(rays.size(), kRayChunk);
  std::vector<std::vector<int32_t>>& chunk_cells = *crossed;
  std::vector<std::vector<int32_t>>& chunk_disoccluded = *disoccluded;  // end cells of rays that crossed map surface
  chunk_cells.assign(n_rchunks, {});
  chunk_disoccluded.assign(n_rchunks, {});
  const double crossing_sq = cfg.crossing_sigma * cfg.crossing_sigma;
  const double sin_min = std::sin(cfg.min_incidence_deg * M_PI / 180.0);
  internal::ForEachChunk(n_rchunks, cfg.num_threads, [&](size_t ci) {
    auto gacc = gauss_index->getConstAccessor();
    auto cacc = cell_index->getConstAccessor();
    std::vector<OccupiedStep> steps;
    std::vector<int32_t>& out = chunk_cells[ci];
    // Occupied neighbours win (as in dynamic removal): a ray passing within hit_clearance of the
    // centroid of this frame's points in a neighbouring cell skims the edge of a surface that is
    // still there (a pole or a pillar whose map Gaussian reaches into the next cell).
    const double clear_sq = cfg.hit_clearance_m * cfg.hit_clearance_m;
    auto near_own_hit = [&](const VoxelKey& key, const Vec3& u) {
      if (!(cfg.hit_clearance_m > 0.0)) return false;
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            if (dx == 0 && dy == 0 && dz == 0) continue;
            const int32_t ni = cacc.getValue(ToCoord(key + VoxelKey(dx, dy, dz)));
            if (ni < 0) continue;
            const Cell& nc = cells[static_cast<size_t>(ni)];
            if (nc.last_hit_frame != f || nc.frame_points == 0) continue;
            const Vec3 q = nc.frame_sum / static_cast<double>(nc.frame_points) - origin;
            if ((q - u * q.dot(u)).squaredNorm() <= clear_sq) return true;
          }
      return false;
    };
    const size_t end = std::min(rays.size(), (ci + 1) * kRayChunk);
    for (size_t r = ci * kRayChunk; r < end; ++r) {
      const ScanRay& ray = rays[r];
      if (!(ray.length > 0.0)) continue;
      const Vec3 u = (ray.target - origin) / ray.length;
      double usable = ray.length;
      if (!ray.truncated) {
        double skip = cfg.surface_margin_m;
        const int32_t eg = gacc.getValue(ToCoord(NdtKey(ray.target)));
        if (eg >= 0 && gauss[static_cast<size_t>(eg)].surf.valid && gauss[static_cast<size_t>(eg)].surf.planar) {
          const double sin_a = std::abs(u.dot(gauss[static_cast<size_t>(eg)].surf.Normal()));
          skip = std::min(cfg.max_grazing_skip_m, cfg.surface_margin_m / std::max(sin_a, 1e-6));
        }
        usable -= skip;
      }
      if (usable <= 0.0) continue;
      const size_t walked = CollectOccupiedSteps(
          origin, ray.target, res, [&](const VoxelKey& k) { return cacc.getValue(ToCoord(k)); }, &steps);
      const size_t n = ray.truncated ? walked : (walked == 0 ? 0 : walked - 1);  // not the end cell
      bool crossed_surface = false, occluded = false;
      for (const OccupiedStep& step : steps) {
        if (step.step >= n || step.t_in >= usable) break;
        const int32_t cell_i = step.value;
        const Cell& c = cells[static_cast<size_t>(cell_i)];
        if (c.last_hit_frame == f || c.last_occupied_frame == f) continue;  // hit by this frame: occupied wins
        const double len = std::min(step.t_out, usable) - step.t_in;
        if (!c.map_surface) {
          if (len >= res / 4) out.push_back(cell_i);  // passed through a cell only this log saw
          continue;
        }
        if (c.gauss < 0) {  // evidence-layer surface without a Gaussian: the ray must go through
          if (len >= res / 2) out.push_back(cell_i);
          continue;
        }
        const MapGauss& g = gauss[static_cast<size_t>(c.gauss)];
        const Vec3 start = (origin - NdtCentre(g.key)) + u * step.t_in - g.surf.Mean();
        // Occlusion (any shape): the ray went through the core of map surface, in a cell this
        // frame did not hit: in the map, what lies beyond was hidden from here. Unless the map's
        // logs saw through that cell themselves: then it hid nothing from them.
        const bool hides = !SeenThroughBefore(c);
        if (!occluded && hides && internal::MinMahalanobisSq(start, u, g.surf.A(), len) <= crossing_sq) {
          occluded = true;
        }
        if (g.last_explained_frame == f) continue;  // this frame saw that surface
        if (!g.removable) {
          // A mixture of surfaces: crossing its Gaussian proves little, but the map's evidence
          // layer may know this cell as solid surface (mixed_min_map_hits).
          if (cfg.mixed_min_map_hits > 0 && c.map_hits >= cfg.mixed_min_map_hits &&
              c.map_misses <= cfg.mixed_max_map_miss_ratio * static_cast<double>(c.map_hits + c.map_misses) &&
              step.t_in < cfg.mixed_max_range_m && len >= res / 2 && !near_own_hit(step.key, u)) {
            out.push_back(cell_i);
            crossed_surface = crossed_surface || hides;
          }
          continue;
        }
        if (g.surf.planar) {
          // A plane is crossed when the segment goes from one side to the other inside the cell,
          // steeply enough, where the plane has extent.
          const Vec3 n = g.surf.Normal();
          const double s0 = n.dot(start), s1 = n.dot(start + u * len), un = u.dot(n);
          if (std::abs(un) < sin_min) continue;
          if (s0 * s1 > 0.0) {
            // The segment stays on one side of the plane. It still goes through the plane's core
            // (a thin surface at a cell boundary holds both cells) when it comes within
            // crossing_sigma of the plane and the ray does cross the plane, before its usable end.
            const double t_cross = step.t_in - s0 / un;
            const double core = cfg.crossing_sigma / std::sqrt(std::max(n.dot(g.surf.A() * n), 1e-12));
            if (!(t_cross > 0.0 && t_cross < usable) || std::min(std::abs(s0), std::abs(s1)) > core) continue;
          }
          const Vec3 at = start - u * (s0 / un);
          if (internal::MahalanobisSq(at, g.surf.A()) > crossing_sq) continue;
        } else if (internal::MinMahalanobisSq(start, u, g.surf.A(), len) > crossing_sq) {
          continue;  // a pole: the ray must pass through its core
        }
        // Last, as it takes 26 lookups: a ray slipping past the silhouette of a surface still there.
        if (near_own_hit(step.key, u)) continue;
        out.push_back(cell_i);
        crossed_surface = crossed_surface || hides;
      }
      if ((crossed_surface || occluded) && !ray.truncated && cfg.ignore_disoccluded) {
        const int32_t end_i = cacc.getValue(ToCoord(ray.end_key));
        if (end_i >= 0) chunk_disoccluded[ci].push_back(end_i);
      }
    }
  });
}

void ChangeAccumulator::Impl::Tally(const std::vector<int32_t>& touched,
                                    const std::vector<std::vector<int32_t>>& crossed,
                                    const std::vector<std::vector<int32_t>>& disoccluded, double looks,
                                    int64_t stamp_ns, FrameChangeStats* st) {
  const uint32_t f = frame_id;
  const std::vector<std::vector<int32_t>>& chunk_cells = crossed;
  const std::vector<std::vector<int32_t>>& chunk_disoccluded = disoccluded;
  for (const auto& chunk : chunk_disoccluded)
    for (int32_t ci : chunk) cells[static_cast<size_t>(ci)].last_disoccluded_frame = f;
  // Unexplained hits, now that the rays tell which ones the frame sees only through map surface
  // (new visibility behind a removed object, not new surface).
  for (int32_t ci : touched) {
    Cell& c = cells[static_cast<size_t>(ci)];
    if (2 * c.frame_unexplained <= c.frame_points) continue;
    if (c.last_disoccluded_frame == f) {
      ++st->disoccluded_cells;
      ++c.disoccluded_frames;
      c.disoccluded_looks += looks;
      continue;
    }
    ++c.unexplained_frames;
    c.unexplained_looks += looks;
    if (c.first_support_ns == 0 || stamp_ns < c.first_support_ns) c.first_support_ns = stamp_ns;
    c.last_support_ns = std::max(c.last_support_ns, stamp_ns);
  }
  for (const auto& chunk : chunk_cells) {
    for (int32_t ci : chunk) {
      Cell& c = cells[static_cast<size_t>(ci)];
      if (c.last_ray_frame == f) continue;
      c.last_ray_frame = f;
      ++c.crossed_frames;
      c.crossed_looks += looks;
      c.last_observed_ns = std::max(c.last_observed_ns, stamp_ns);
      if (c.map_surface) {
        ++st->crossed_cells;
        if (c.first_support_ns == 0 || stamp_ns < c.first_support_ns) c.first_support_ns = stamp_ns;
        c.last_support_ns = std::max(c.last_support_ns, stamp_ns);
      }
    }
  }
}

ChangeMask ChangeAccumulator::Finish() const {
  const Impl& m = *impl_;
  const ChangeConfig& cfg = m.config;
  ChangeMaskStats stats = m.stats;
  auto confidence = [&](double ratio, double support_looks) {
    return std::clamp(ratio, 0.0, 1.0) * (1.0 - std::exp(-support_looks / cfg.min_support_looks));
  };
  // A change needs min_support_looks of independent looks from at least min_support_frames frames.
  auto supported = [&](double looks, uint32_t frames) {
    return looks >= cfg.min_support_looks && frames >= cfg.min_support_frames;
  };

  std::vector<ChangeCell> out;
  std::vector<int32_t> out_of(m.cells.size(), -1);        // cell index -> index in out
  std::vector<size_t> cell_of;                            // index in out -> cell index
  std::vector<std::pair<size_t, ChangeType>> few_frames;  // (index in out, the type it would have)
  for (size_t i = 0; i < m.cells.size(); ++i) {
    const Impl::Cell& c = m.cells[i];
    ChangeCell cc;
    cc.key = c.key;
    cc.map_surface = c.map_surface != 0;
    cc.hit_frames = c.hit_frames;
    cc.unexplained_frames = c.unexplained_frames;
    cc.crossed_frames = c.crossed_frames;
    cc.observed_frames = c.hit_frames + c.crossed_frames;
    cc.unexplained_looks = c.unexplained_looks;
    cc.crossed_looks = c.crossed_looks;
    cc.disoccluded_looks = c.disoccluded_looks;
    cc.map_hits = c.map_hits;
    cc.observed_looks = c.hit_looks + c.crossed_looks;
    cc.first_support_ns = c.first_support_ns;
    cc.last_support_ns = c.last_support_ns;
    cc.last_observed_ns = c.last_observed_ns;
    if (cc.observed_frames == 0) continue;
    const double obs = cc.observed_looks;
    // The evidence of a removal (seen through before, by the logs that built the map: crossing it
    // again is no change) and of new surface, in looks; then the frames decide: enough of them
    // make a change, fewer a candidate that joins a change it touches (few_frames_join).
    const bool removed = cc.map_surface && !m.SeenThroughBefore(c) && c.crossed_looks >= cfg.min_support_looks &&
                         c.crossed_looks >= cfg.removed_min_ratio * obs;
    const bool added = c.unexplained_looks >= cfg.min_support_looks && c.unexplained_looks >= cfg.added_min_ratio * obs;
    const ChangeType new_surface = cc.map_surface ? ChangeType::kChanged : ChangeType::kAdded;
    if (removed && c.crossed_frames >= cfg.min_support_frames) {
      cc.type = ChangeType::kRemoved;
      cc.support = c.crossed_frames;
      cc.support_looks = c.crossed_looks;
    } else if (added && c.unexplained_frames >= cfg.min_support_frames) {
      cc.type = new_surface;
      cc.support = c.unexplained_frames;
      cc.support_looks = c.unexplained_looks;
    } else if (cfg.few_frames_join && removed && c.crossed_frames > 0) {
      few_frames.emplace_back(out.size(), ChangeType::kRemoved);
    } else if (cfg.few_frames_join && added && c.unexplained_frames > 0) {
      few_frames.emplace_back(out.size(), new_surface);
    }
    if (cc.type != ChangeType::kNone) cc.confidence = confidence(cc.support_looks / obs, cc.support_looks);
    out_of[i] = static_cast<int32_t>(out.size());
    cell_of.push_back(i);
    out.push_back(cc);
  }
  // Distribution mismatch: the log's plane of an NDT voxel turned away from the map's.
  const double cos_max = std::cos(cfg.changed_normal_angle_deg * M_PI / 180.0);
  auto cacc = m.cell_index->getConstAccessor();
  for (const Impl::MapGauss& g : m.gauss) {
    if (!g.surf.valid || !g.surf.planar || !supported(g.log_looks, g.log_frames) ||
        g.log_stats.count < cfg.changed_min_points) {
      continue;
    }
    Vec3 n_log;
    if (!internal::PlaneNormal(g.log_stats, m.surface_params.planar_ratio, &n_log)) continue;
    if (std::abs(n_log.dot(g.surf.Normal().normalized())) >= cos_max) continue;
    for (int dx = 0; dx < m.sub; ++dx)
      for (int dy = 0; dy < m.sub; ++dy)
        for (int dz = 0; dz < m.sub; ++dz) {
          const int32_t ci = cacc.getValue(ToCoord(g.key * m.sub + VoxelKey(dx, dy, dz)));
          if (ci < 0 || out_of[static_cast<size_t>(ci)] < 0) continue;
          ChangeCell& cc = out[static_cast<size_t>(out_of[static_cast<size_t>(ci)])];
          const double hit_looks = m.cells[static_cast<size_t>(ci)].hit_looks;
          if (cc.type != ChangeType::kNone || !supported(hit_looks, cc.hit_frames)) continue;
          cc.type = ChangeType::kChanged;
          cc.support = std::min(cc.hit_frames, g.log_frames);
          cc.support_looks = std::min(hit_looks, g.log_looks);
          cc.confidence = confidence(hit_looks / cc.observed_looks, cc.support_looks);
        }
  }
  // Whether an observed cell among the 26 neighbours of `key` satisfies `pred`.
  auto touches = [&](const VoxelKey& key, auto&& pred) {
    for (int dx = -1; dx <= 1; ++dx)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dz = -1; dz <= 1; ++dz) {
          const int32_t ci = cacc.getValue(ToCoord(key + VoxelKey(dx, dy, dz)));
          if (ci >= 0 && out_of[static_cast<size_t>(ci)] >= 0 &&
              pred(out[static_cast<size_t>(out_of[static_cast<size_t>(ci)])])) {
            return true;
          }
        }
    return false;
  };
  auto new_surface = [](const ChangeCell& n) { return n.type == ChangeType::kAdded || n.type == ChangeType::kChanged; };
  // A cell with the looks and the ratio of a change but from fewer than min_support_frames frames
  // (a keyframe log sees an object's edge from one frame) joins a change of its kind that it
  // touches (26-neighbourhood, one step). Alone it could be one frame's noise, so it does not
  // count towards a region's min_cells (ChangeCell::joined).
  {
    std::vector<std::pair<size_t, ChangeType>> joined;
    for (const auto& [o, type] : few_frames) {
      const bool removed = type == ChangeType::kRemoved;
      if (touches(out[o].key,
                  [&](const ChangeCell& n) { return removed ? n.type == ChangeType::kRemoved : new_surface(n); })) {
        joined.emplace_back(o, type);
      }
    }
    for (const auto& [o, type] : joined) {
      ChangeCell& cc = out[o];
      const Impl::Cell& c = m.cells[cell_of[o]];
      cc.type = type;
      cc.support = type == ChangeType::kRemoved ? c.crossed_frames : c.unexplained_frames;
      cc.support_looks = type == ChangeType::kRemoved ? c.crossed_looks : c.unexplained_looks;
      cc.confidence = confidence(cc.support_looks / cc.observed_looks, cc.support_looks);
      cc.joined = true;
    }
  }
  // Hysteresis for new surface: a cell with weaker evidence (grow_ratio_factor × added_min_ratio,
  // in at least grow_min_looks looks) joins an added or changed cell (not a joined one) it touches
  // (26-neighbourhood, one step). A new object's edge and far-side cells are observed less well
  // (fewer points, more grazing passes); a weak cell alone stays no change.
  if (cfg.grow_ratio_factor > 0.0) {
    std::vector<size_t> grown;
    for (size_t o = 0; o < out.size(); ++o) {
      const ChangeCell& cc = out[o];
      if (cc.type != ChangeType::kNone || cc.unexplained_frames == 0 || cc.unexplained_looks < cfg.grow_min_looks ||
          cc.unexplained_looks < cfg.grow_ratio_factor * cfg.added_min_ratio * cc.observed_looks) {
        continue;
      }
      // Nor is new visibility: a cell frames saw mostly only through map surface (the ground
      // behind a removed screen) has its weak evidence from the frames whose rays missed that
      // surface.
      if (m.cells[cell_of[o]].disoccluded_looks >= cc.unexplained_looks) continue;
      if (touches(cc.key, [&](const ChangeCell& n) { return !n.joined && new_surface(n); })) grown.push_back(o);
    }
    for (size_t o : grown) {  // after the scan: growth is one step, not transitive
      ChangeCell& cc = out[o];
      cc.type = cc.map_surface ? ChangeType::kChanged : ChangeType::kAdded;
      cc.support = cc.unexplained_frames;
      cc.support_looks = cc.unexplained_looks;
      cc.confidence = confidence(cc.support_looks / cc.observed_looks, cc.support_looks);
    }
  }
  // Surface the map does not explain: added and changed cells, and cells below every change
  // threshold with weaker evidence of it.
  for (size_t o = 0; o < out.size(); ++o) {
    ChangeCell& cc = out[o];
    const bool weak = cfg.disagree_min_ratio > 0.0 && cc.type == ChangeType::kNone && cc.unexplained_frames > 0 &&
                      cc.unexplained_looks >= cfg.disagree_min_ratio * cc.observed_looks &&
                      m.cells[cell_of[o]].disoccluded_looks < cc.unexplained_looks;
    cc.disagrees = cc.type == ChangeType::kAdded || cc.type == ChangeType::kChanged || weak;
  }
  std::sort(out.begin(), out.end(),
            [](const ChangeCell& a, const ChangeCell& b) { return VoxelKeyLess(a.key, b.key); });
  stats.observed_cells = out.size();
  for (const ChangeCell& c : out) {
    stats.added += c.type == ChangeType::kAdded;
    stats.removed += c.type == ChangeType::kRemoved;
    stats.changed += c.type == ChangeType::kChanged;
  }
  return ChangeMask(cfg.resolution_m, m.tile_size, std::move(out), stats);
}

}  // namespace hdmap::core
