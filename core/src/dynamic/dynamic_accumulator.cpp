#include "hdmap/core/dynamic/dynamic_accumulator.hpp"

#include <openvdb/openvdb.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "../common/parallel_chunks.hpp"
#include "../common/surface_gaussian.hpp"

namespace hdmap::core {
namespace {

constexpr size_t kRayChunk = 512;  // rays per chunk (fixed: determinism does not depend on it)

openvdb::Coord ToCoord(const VoxelKey& k) { return openvdb::Coord(k.x(), k.y(), k.z()); }

bool InRange01(double v) { return v >= 0.0 && v <= 1.0; }

}  // namespace

Status DynamicConfig::Validate() const {
  auto positive = [](double v) { return v > 0.0 && std::isfinite(v); };
  if (!positive(resolution_m)) return Status::InvalidArgument("dynamic: resolution_m must be > 0");
  if (!(min_range_m >= 0.0) || !positive(max_range_m) || !(min_range_m < max_range_m)) {
    return Status::InvalidArgument("dynamic: need 0 <= min_range_m < max_range_m");
  }
  if (!(eigenvalue_floor_ratio > 0.0 && eigenvalue_floor_ratio <= 1.0)) {
    return Status::InvalidArgument("dynamic: eigenvalue_floor_ratio must be in (0, 1]");
  }
  if (!positive(sigma_floor_m)) return Status::InvalidArgument("dynamic: sigma_floor_m must be > 0");
  if (!InRange01(planar_ratio)) return Status::InvalidArgument("dynamic: planar_ratio must be in [0, 1]");
  if (!positive(sparse_sigma_m)) return Status::InvalidArgument("dynamic: sparse_sigma_m must be > 0");
  if (!(hit_clearance_m >= 0.0) || !std::isfinite(hit_clearance_m)) {
    return Status::InvalidArgument("dynamic: hit_clearance_m must be >= 0");
  }
  if (!(min_incidence_deg >= 0.0 && min_incidence_deg < 90.0)) {
    return Status::InvalidArgument("dynamic: min_incidence_deg must be in [0, 90)");
  }
  if (!positive(crossing_sigma)) return Status::InvalidArgument("dynamic: crossing_sigma must be > 0");
  if (skip_voxels_before_hit < 0 || skip_voxels_before_hit > 16) {
    return Status::InvalidArgument("dynamic: skip_voxels_before_hit must be in [0, 16]");
  }
  if (!(surface_margin_m >= 0.0) || !(max_grazing_skip_m >= 0.0) || !std::isfinite(max_grazing_skip_m)) {
    return Status::InvalidArgument("dynamic: surface_margin_m and max_grazing_skip_m must be >= 0");
  }
  if (min_misses < 1) return Status::InvalidArgument("dynamic: min_misses must be >= 1");
  if (!InRange01(min_miss_ratio) || !InRange01(grow_min_miss_ratio)) {
    return Status::InvalidArgument("dynamic: miss ratios must be in [0, 1]");
  }
  if (grow_min_misses < 1) return Status::InvalidArgument("dynamic: grow_min_misses must be >= 1");
  if (grow_iterations < 0 || grow_iterations > 16) {
    return Status::InvalidArgument("dynamic: grow_iterations must be in [0, 16]");
  }
  if (!InRange01(persistent_hit_share))
    return Status::InvalidArgument("dynamic: persistent_hit_share must be in [0, 1]");
  if (min_mixed_scans < 1) return Status::InvalidArgument("dynamic: min_mixed_scans must be >= 1");
  if (!InRange01(min_mixed_share)) return Status::InvalidArgument("dynamic: min_mixed_share must be in [0, 1]");
  if (!positive(static_part_sigma)) return Status::InvalidArgument("dynamic: static_part_sigma must be > 0");
  if (!positive(part_max_sigma_m)) return Status::InvalidArgument("dynamic: part_max_sigma_m must be > 0");
  if (!(co_miss_crossing_sigma >= crossing_sigma) || !std::isfinite(co_miss_crossing_sigma))
    return Status::InvalidArgument("dynamic: co_miss_crossing_sigma must be finite and >= crossing_sigma");
  if (num_threads < 0) return Status::InvalidArgument("dynamic: num_threads must be >= 0");
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// DynamicMap

struct DynamicMap::Impl {
  double res = 0.5;
  double static_part_sq = 9.0;
  openvdb::Int32Grid::ConstPtr index;          // voxel key -> index into voxels (background -1)
  openvdb::Int32Grid::Ptr dynamic_index;       // dynamic voxels only, what Dynamic() reads: 0 for a whole
                                               // voxel, -2 - p for a mixed one (p: index into parts)
  std::vector<DynamicVoxel> voxels;            // index order
  std::vector<internal::PackedSurface> parts;  // persistent parts of mixed voxels
  DynamicMapStats stats;

  // Index of the surface voxel containing p (its key in *k), or -1 (none, or p non-finite / out of range).
  int32_t IndexOf(openvdb::Int32Grid::ConstAccessor& acc, const Vec3& p, VoxelKey* k) const {
    if (!CheckedKeyOfPoint(p, res, k)) return -1;
    return acc.getValue(ToCoord(*k));
  }

  // `acc` reads dynamic_index. Dynamic voxels are a small share of the surface, so most points
  // meet a sparse tree (often no leaf) instead of a dense one: per point this was the largest
  // cost of RemoveDynamic and of the truth scoring (perf, pipeline bench). One division per axis
  // serves the range check and the key (CheckedKeyOfPoint). The grid's value says all that is
  // needed, so no voxel record is read (that read was a cache miss per point).
  bool Dynamic(openvdb::Int32Grid::ConstAccessor& acc, const Vec3& p) const {
    VoxelKey k;
    if (!CheckedKeyOfPoint(p, res, &k)) return false;
    const int32_t v = acc.getValue(ToCoord(k));
    if (v == -1) return false;
    if (v >= 0) return true;
    const internal::PackedSurface& part = parts[static_cast<size_t>(-2 - v)];
    return internal::MahalanobisSq(p - VoxelCentre(k, res) - part.Mean(), part.A()) > static_part_sq;
  }
};

double DynamicMap::resolution() const { return impl_->res; }
const DynamicMapStats& DynamicMap::stats() const { return impl_->stats; }

bool DynamicMap::IsDynamic(const Vec3& p) const {
  auto acc = impl_->dynamic_index->getConstAccessor();
  return impl_->Dynamic(acc, p);
}

std::vector<uint8_t> DynamicMap::DynamicMask(const Points& pts) const {
  std::vector<uint8_t> mask(pts.size(), 0);
  auto acc = impl_->dynamic_index->getConstAccessor();
  for (size_t i = 0; i < pts.size(); ++i) mask[i] = impl_->Dynamic(acc, pts[i]) ? 1 : 0;
  return mask;
}

Points DynamicMap::RemoveDynamic(const Points& pts, Points* removed) const {
  Points kept;
  kept.reserve(pts.size());
  auto acc = impl_->dynamic_index->getConstAccessor();
  for (const Vec3& p : pts) {
    if (!p.allFinite()) continue;
    if (impl_->Dynamic(acc, p)) {
      if (removed) removed->push_back(p);
    } else {
      kept.push_back(p);
    }
  }
  return kept;
}

const DynamicVoxel* DynamicMap::Find(const Vec3& p) const {
  auto acc = impl_->index->getConstAccessor();
  VoxelKey k;
  const int32_t i = impl_->IndexOf(acc, p, &k);
  return i < 0 ? nullptr : &impl_->voxels[static_cast<size_t>(i)];
}

std::vector<DynamicVoxel> DynamicMap::SortedVoxels() const {
  std::vector<DynamicVoxel> out = impl_->voxels;
  std::sort(out.begin(), out.end(),
            [](const DynamicVoxel& a, const DynamicVoxel& b) { return VoxelKeyLess(a.key, b.key); });
  return out;
}

Points DynamicMap::StaticVoxelCentres() const {
  Points out;
  for (const DynamicVoxel& v : SortedVoxels())
    if (!v.dynamic) out.push_back(VoxelCentre(v.key, impl_->res));
  return out;
}

// ---------------------------------------------------------------------------------------------
// DynamicAccumulator

struct DynamicAccumulator::Impl {
  struct Counts {
    uint32_t hits = 0, misses = 0, grazing = 0, co_misses = 0;
    uint32_t last_hit_scan = 0, last_miss_scan = 0;  // scan ids start at 1
    int64_t last_ns = 0;
  };
  enum class Kind : uint8_t { kMiss, kGrazing, kCoMiss };
  struct MissEntry {
    int32_t voxel;
    Kind kind;
  };

  DynamicConfig config;
  internal::SurfaceParams surface_params;
  openvdb::Int32Grid::Ptr index = openvdb::Int32Grid::create(-1);
  std::vector<VoxelKey> keys;
  std::vector<VoxelStats> stats;                      // phase 1 only (freed when frozen)
  std::vector<internal::PackedSurface> surfaces;      // phase 2
  std::vector<Counts> counts;                         // phase 2
  std::vector<Eigen::Vector3f> scan_hit;              // phase 2: this scan's ray target, relative to the voxel centre
  std::vector<internal::PackedSurface> scan_surface;  // phase 2: this scan's surface in the voxel (valid when hit)
  std::vector<uint8_t> scan_thin;                     // phase 2: ... and whether it is thin (part_max_sigma)
  std::vector<int32_t> part_of;                       // phase 2: voxel -> index into parts, or -1
  std::vector<VoxelStats> parts;                      // hits of the scans that gave co-misses (persistent parts)
  bool frozen = false;
  uint32_t scan_id = 0;
  size_t surface_scans = 0, ray_scans = 0;
  std::vector<std::vector<MissEntry>> chunk_misses;  // scratch reused across scans
  std::vector<ScanRay> rays;
  RayScratch ray_scratch;

  void Freeze() {
    if (frozen) return;
    const double res = config.resolution_m;
    surfaces.resize(stats.size());
    auto acc = index->getConstAccessor();
    for (size_t i = 0; i < stats.size(); ++i) {
      internal::PackedSurface& sf = surfaces[i];
      sf = internal::MakeSurface(stats[i], surface_params);
      if (!sf.valid || sf.planar) continue;
      // Not planar by itself (sparse, a ring segment, an edge): the grazing tolerance uses the
      // plane of its 3×3×3 neighbourhood, when that is planar.
      VoxelStats ctx;
      const VoxelKey& k = keys[i];
      const Vec3 c = VoxelCentre(k, res);
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            const VoxelKey nk = k + VoxelKey(dx, dy, dz);
            const int32_t j = acc.getValue(ToCoord(nk));
            if (j >= 0) ctx.Merge(stats[static_cast<size_t>(j)].Shifted(c - VoxelCentre(nk, res)));
          }
      Vec3 n;
      if (internal::PlaneNormal(ctx, surface_params.planar_ratio, &n)) {
        for (int a = 0; a < 3; ++a) sf.normal[a] = static_cast<float>(n[a]);
        sf.planar = 1;
      }
    }
    counts.assign(stats.size(), Counts{});
    scan_hit.assign(stats.size(), Eigen::Vector3f::Zero());
    scan_surface.assign(stats.size(), internal::PackedSurface{});
    scan_thin.assign(stats.size(), 0);
    part_of.assign(stats.size(), -1);
    stats.clear();
    stats.shrink_to_fit();
    frozen = true;
  }

  // --- the parts of AddRayScan, in order (scan_id is the scan's) ---
  // Hits (sequential): the voxels this scan must not see through, with this scan's ray target
  // and own surface per voxel for the clearance tests. Returns each ray's end voxel (or -1).
  std::vector<int32_t> MarkHits(int64_t stamp_ns, DynamicScanStats* st);
  // Misses (parallel, read-only on the grid, the surfaces and this scan's hits): per chunk of
  // rays the voxels whose surface one of its rays crossed (chunk_misses). Returns the voxels
  // traversed per chunk.
  std::vector<size_t> CollectMisses(const Vec3& origin, const std::vector<int32_t>& end_index);
  // At most one miss per voxel and scan, applied in fixed sweeps; returns the thin co-missed voxels.
  std::vector<int32_t> ApplyMisses(size_t n_chunks, int64_t stamp_ns, DynamicScanStats* st);
  // The persistent part of the co-missed voxels: this scan's points in them.
  void AddPersistentParts(const Points& pts, const Vec3& origin, std::vector<int32_t> co_missed);
};

DynamicAccumulator::DynamicAccumulator(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DynamicAccumulator::~DynamicAccumulator() = default;
DynamicAccumulator::DynamicAccumulator(DynamicAccumulator&&) noexcept = default;
DynamicAccumulator& DynamicAccumulator::operator=(DynamicAccumulator&&) noexcept = default;

Result<DynamicAccumulator> DynamicAccumulator::Create(const DynamicConfig& config) {
  HDMAP_RETURN_IF_ERROR(config.Validate());
  openvdb::initialize();
  auto impl = std::make_unique<Impl>();
  impl->config = config;
  impl->surface_params.eigenvalue_floor_ratio = config.eigenvalue_floor_ratio;
  impl->surface_params.sigma_floor_m = config.sigma_floor_m;
  impl->surface_params.min_gaussian_points = config.min_gaussian_points;
  impl->surface_params.blob_sigma = config.sparse_sigma_m;
  impl->surface_params.planar_ratio = config.planar_ratio;
  return DynamicAccumulator(std::move(impl));
}

const DynamicConfig& DynamicAccumulator::config() const { return impl_->config; }
size_t DynamicAccumulator::NumVoxels() const { return impl_->keys.size(); }

size_t DynamicAccumulator::MemoryBytes() const {
  const Impl& m = *impl_;
  size_t b = static_cast<size_t>(m.index->memUsage());
  b += m.keys.capacity() * sizeof(VoxelKey) + m.stats.capacity() * sizeof(VoxelStats);
  b += m.surfaces.capacity() * sizeof(internal::PackedSurface) + m.counts.capacity() * sizeof(Impl::Counts);
  b += m.scan_hit.capacity() * sizeof(Eigen::Vector3f) + m.part_of.capacity() * sizeof(int32_t);
  b += m.scan_surface.capacity() * sizeof(internal::PackedSurface) + m.scan_thin.capacity();
  b += m.parts.capacity() * sizeof(VoxelStats);
  for (const auto& c : m.chunk_misses) b += c.capacity() * sizeof(Impl::MissEntry);
  b += m.rays.capacity() * sizeof(ScanRay) + m.ray_scratch.entries.capacity() * sizeof(m.ray_scratch.entries[0]);
  return b;
}

Status DynamicAccumulator::AddSurfaceScan(const Points& pts, const Vec3& origin) {
  Impl& m = *impl_;
  if (m.frozen) return Status::FailedPrecondition("dynamic: AddSurfaceScan after ray casting began");
  if (!origin.allFinite()) return Status::InvalidArgument("dynamic: non-finite sensor origin");
  const double res = m.config.resolution_m;
  const double min_sq = m.config.min_range_m * m.config.min_range_m;
  const double max_sq = m.config.max_range_m * m.config.max_range_m;
  auto acc = m.index->getAccessor();
  for (const Vec3& p : pts) {
    if (!p.allFinite()) continue;
    const double r2 = (p - origin).squaredNorm();
    VoxelKey k;
    if (r2 < min_sq || r2 > max_sq || !CheckedKeyOfPoint(p, res, &k)) continue;
    const openvdb::Coord c = ToCoord(k);
    int32_t i = acc.getValue(c);
    if (i < 0) {
      i = static_cast<int32_t>(m.keys.size());
      acc.setValue(c, i);
      m.keys.push_back(k);
      m.stats.emplace_back();
    }
    m.stats[static_cast<size_t>(i)].Add(p - VoxelCentre(k, res));
  }
  ++m.surface_scans;
  return Status::Ok();
}

Result<DynamicScanStats> DynamicAccumulator::AddRayScan(const Points& pts, const Vec3& origin, int64_t stamp_ns) {
  Impl& m = *impl_;
  if (!origin.allFinite()) return Status::InvalidArgument("dynamic: non-finite sensor origin");
  m.Freeze();
  const DynamicConfig& cfg = m.config;
  ++m.scan_id;
  ++m.ray_scans;

  DynamicScanStats st;
  for (const Vec3& p : pts) st.points += p.allFinite() ? 1 : 0;
  DownsampleRays(pts, origin, {cfg.resolution_m, cfg.min_range_m, cfg.max_range_m}, &m.rays, &m.ray_scratch);
  st.rays = m.rays.size();

  const std::vector<int32_t> end_index = m.MarkHits(stamp_ns, &st);
  const std::vector<size_t> chunk_steps = m.CollectMisses(origin, end_index);
  for (size_t steps : chunk_steps) st.voxels_traversed += steps;
  const std::vector<int32_t> co_missed = m.ApplyMisses(chunk_steps.size(), stamp_ns, &st);
  m.AddPersistentParts(pts, origin, co_missed);
  return st;
}

std::vector<int32_t> DynamicAccumulator::Impl::MarkHits(int64_t stamp_ns, DynamicScanStats* st) {
  const DynamicConfig& cfg = config;
  const double res = cfg.resolution_m;
  const uint32_t scan = scan_id;
  // Hits first (sequential): they mark the voxels this scan must not see through and keep this
  // scan's ray target per voxel for the clearance tests.
  std::vector<int32_t> end_index(rays.size(), -1);
  const double part_max_var = cfg.part_max_sigma_m * cfg.part_max_sigma_m;
  {
    auto acc = index->getConstAccessor();
    for (size_t r = 0; r < rays.size(); ++r) {
      if (rays[r].truncated) {
        ++st->truncated_rays;
        continue;
      }
      const int32_t i = acc.getValue(ToCoord(rays[r].end_key));
      end_index[r] = i;
      if (i < 0) {
        ++st->unknown_end_voxels;
        continue;
      }
      Counts& c = counts[static_cast<size_t>(i)];
      if (c.last_hit_scan != scan) {
        c.last_hit_scan = scan;
        ++c.hits;
        ++st->hit_voxels;
      }
      c.last_ns = std::max(c.last_ns, stamp_ns);
      scan_hit[static_cast<size_t>(i)] = (rays[r].target - VoxelCentre(rays[r].end_key, res)).cast<float>();
      // This scan's own surface in the voxel, for the co-miss test (across-surface distance).
      internal::PackedSurface& own = scan_surface[static_cast<size_t>(i)];
      own = internal::PackedSurface{};
      scan_thin[static_cast<size_t>(i)] = 0;
      Vec3 mean;
      Mat3 a;
      double across_var = 0.0;
      if (internal::AcrossSurfaceInverse(rays[r].stats, res / 2, cfg.sigma_floor_m, &mean, &a, 0.0, &across_var)) {
        own = internal::Pack(mean, a);
        // Only a thin surface may become (part of) the voxel's persistent part.
        scan_thin[static_cast<size_t>(i)] = across_var <= part_max_var ? 1 : 0;
      }
    }
  }

  return end_index;
}

std::vector<size_t> DynamicAccumulator::Impl::CollectMisses(const Vec3& origin, const std::vector<int32_t>& end_index) {
  const DynamicConfig& cfg = config;
  const double res = cfg.resolution_m;
  const uint32_t scan = scan_id;
  // Misses (parallel, read-only on the grid, the surfaces and this scan's hits): each chunk lists
  // the voxels whose surface one of its rays crossed.
  const size_t n_chunks = internal::NumChunks(rays.size(), kRayChunk);
  chunk_misses.resize(std::max(chunk_misses.size(), n_chunks));
  std::vector<size_t> chunk_steps(n_chunks, 0);
  const size_t skip_last = static_cast<size_t>(cfg.skip_voxels_before_hit) + 1;  // + the end voxel
  const double crossing_sq = cfg.crossing_sigma * cfg.crossing_sigma;
  const double co_crossing_sq = cfg.co_miss_crossing_sigma * cfg.co_miss_crossing_sigma;
  const double clearance_sq = cfg.hit_clearance_m * cfg.hit_clearance_m;
  const double static_part_sq = cfg.static_part_sigma * cfg.static_part_sigma;
  const double sin_min_incidence = std::sin(cfg.min_incidence_deg * M_PI / 180.0);
  internal::ForEachChunk(n_chunks, cfg.num_threads, [&](size_t ci) {
    std::vector<MissEntry>& out = chunk_misses[ci];
    out.clear();
    auto acc = index->getConstAccessor();
    std::vector<OccupiedStep> steps;
    // Does this scan have a hit within the clearance of x (relative to the centre of `key`) in
    // `key`'s neighbourhood (with_self: `key` itself included)?
    auto near_hit = [&](const VoxelKey& key, const Vec3& x, bool with_self) {
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy)
          for (int dz = -1; dz <= 1; ++dz) {
            if (!with_self && dx == 0 && dy == 0 && dz == 0) continue;
            const int32_t j = acc.getValue(ToCoord(key + VoxelKey(dx, dy, dz)));
            if (j < 0 || counts[static_cast<size_t>(j)].last_hit_scan != scan) continue;
            const Vec3 h = scan_hit[static_cast<size_t>(j)].cast<double>() + Vec3(dx, dy, dz) * res;
            if ((h - x).squaredNorm() <= clearance_sq) return true;
          }
      return false;
    };
    // Does x (relative to the centre of voxel i, hit by this scan) lie clear of this scan's own
    // surface there: further than static_part_sigma across it (1-2 points: than hit_clearance)?
    auto clear_of_scan_surface = [&](size_t i, const Vec3& x) {
      const internal::PackedSurface& own = scan_surface[i];
      if (!own.valid) return (x - scan_hit[i].cast<double>()).squaredNorm() > clearance_sq;
      return internal::MahalanobisSq(x - own.Mean(), own.A()) > static_part_sq;
    };
    const size_t r_end = std::min(rays.size(), (ci + 1) * kRayChunk);
    for (size_t r = ci * kRayChunk; r < r_end; ++r) {
      const ScanRay& ray = rays[r];
      if (!(ray.length > 0.0)) continue;
      const Vec3 u = (ray.target - origin) / ray.length;
      double usable = ray.length;  // misses only for t < usable
      size_t drop = 0;             // voxels at the end of the walk that get no miss
      if (!ray.truncated) {
        drop = skip_last;
        double skip = cfg.surface_margin_m;
        const int32_t ei = end_index[r];
        if (ei >= 0) {
          const internal::PackedSurface& es = surfaces[static_cast<size_t>(ei)];
          if (es.planar) {
            const double sin_a = std::abs(u.dot(es.Normal()));
            skip = std::min(cfg.max_grazing_skip_m, cfg.surface_margin_m / std::max(sin_a, 1e-6));
          }
        }
        usable -= skip;
      }
      if (usable <= 0.0) continue;
      const size_t walked = CollectOccupiedSteps(
          origin, ray.target, res, [&](const VoxelKey& k) { return acc.getValue(ToCoord(k)); }, &steps);
      chunk_steps[ci] += walked;
      const size_t n = walked > drop ? walked - drop : 0;
      for (const OccupiedStep& step : steps) {
        if (step.step >= n || step.t_in >= usable) break;
        const int32_t i = step.value;
        const internal::PackedSurface& sf = surfaces[static_cast<size_t>(i)];
        if (!sf.valid) continue;
        const double len = std::min(step.t_out, usable) - step.t_in;
        const Vec3 start = (origin - VoxelCentre(step.key, res)) + u * step.t_in - sf.Mean();
        const Mat3 a = sf.A();
        const double d2 = internal::MinMahalanobisSq(start, u, a, len);
        const bool hit_here = counts[static_cast<size_t>(i)].last_hit_scan == scan;
        if (d2 > (hit_here ? co_crossing_sq : crossing_sq)) continue;
        // The crossing point, relative to the voxel's centre.
        const Vec3 x = start + sf.Mean() + u * internal::ClosestParam(start, u, a, len);
        // Weak evidence: crossing a plane edge-on.
        const bool weak = sf.planar && std::abs(u.dot(sf.Normal())) < sin_min_incidence;
        if (hit_here) {
          // Hit by this scan: occupied wins, unless the ray crossed clear of this scan's surface
          // in the voxel (and of its hits nearby).
          if (!weak && clear_of_scan_surface(static_cast<size_t>(i), x) && !near_hit(step.key, x, false)) {
            out.push_back({i, Kind::kCoMiss});
          }
          continue;
        }
        if (cfg.hit_clearance_m > 0.0 && near_hit(step.key, x, false)) continue;
        out.push_back({i, weak ? Kind::kGrazing : Kind::kMiss});
      }
    }
  });

  return chunk_steps;
}

std::vector<int32_t> DynamicAccumulator::Impl::ApplyMisses(size_t n_chunks, int64_t stamp_ns, DynamicScanStats* st) {
  const uint32_t scan = scan_id;
  // Per scan a voxel gets at most one miss: a real one if any ray gave one, else a grazing one
  // (hit voxels: at most one co-miss). Kinds are applied in fixed sweeps, so the outcome does not
  // depend on the chunk order.
  std::vector<int32_t> co_missed;
  for (Kind kind : {Kind::kMiss, Kind::kGrazing, Kind::kCoMiss}) {
    for (size_t ci = 0; ci < n_chunks; ++ci) {
      for (const MissEntry& e : chunk_misses[ci]) {
        if (e.kind != kind) continue;
        Counts& c = counts[static_cast<size_t>(e.voxel)];
        if (c.last_miss_scan == scan) continue;
        c.last_miss_scan = scan;
        c.last_ns = std::max(c.last_ns, stamp_ns);
        if (kind == Kind::kMiss) {
          ++c.misses;
          ++st->miss_voxels;
        } else if (kind == Kind::kGrazing) {
          ++c.grazing;
          ++st->grazing_voxels;
        } else {
          ++c.co_misses;
          ++st->co_miss_voxels;
          if (scan_thin[static_cast<size_t>(e.voxel)]) co_missed.push_back(e.voxel);
        }
      }
    }
  }
  return co_missed;
}

void DynamicAccumulator::Impl::AddPersistentParts(const Points& pts, const Vec3& origin,
                                                  std::vector<int32_t> co_missed) {
  const DynamicConfig& cfg = config;
  const double res = cfg.resolution_m;
  // The persistent part of a voxel: this scan's points in it when the scan also saw through it
  // and they lie on a thin surface (a scan that still held the transient object there does not).
  if (!co_missed.empty()) {
    std::sort(co_missed.begin(), co_missed.end());
    for (int32_t v : co_missed) {
      int32_t& slot = part_of[static_cast<size_t>(v)];
      if (slot < 0) {
        slot = static_cast<int32_t>(parts.size());
        parts.emplace_back();
      }
    }
    auto acc = index->getConstAccessor();
    const double min_sq = cfg.min_range_m * cfg.min_range_m, max_sq = cfg.max_range_m * cfg.max_range_m;
    for (const Vec3& p : pts) {
      if (!p.allFinite()) continue;
      const double r2 = (p - origin).squaredNorm();
      VoxelKey k;
      if (r2 < min_sq || r2 > max_sq || !CheckedKeyOfPoint(p, res, &k)) continue;
      const int32_t i = acc.getValue(ToCoord(k));
      if (i < 0 || !std::binary_search(co_missed.begin(), co_missed.end(), i)) continue;
      parts[static_cast<size_t>(part_of[static_cast<size_t>(i)])].Add(p - VoxelCentre(k, res));
    }
  }
}

DynamicMap DynamicAccumulator::Classify() {
  Impl& m = *impl_;
  m.Freeze();
  const DynamicConfig& cfg = m.config;
  auto impl = std::make_shared<DynamicMap::Impl>();
  impl->res = cfg.resolution_m;
  impl->static_part_sq = cfg.static_part_sigma * cfg.static_part_sigma;
  impl->index = m.index;  // frozen: phase 2 never changes the grid
  const size_t n = m.keys.size();
  impl->voxels.resize(n);
  std::vector<int32_t> dynamic_value(n, 0);  // in dynamic_index: 0 (whole voxel) or -2 - part (mixed)
  auto ratio_ok = [](uint32_t misses, uint32_t hits, double ratio) {
    return static_cast<double>(misses) >= ratio * static_cast<double>(hits + misses);
  };
  const uint32_t min_mixed = std::max<uint32_t>(cfg.min_mixed_scans, 1);
  size_t seeds = 0, mixed = 0;
  for (size_t i = 0; i < n; ++i) {
    DynamicVoxel& v = impl->voxels[i];
    const Impl::Counts& c = m.counts[i];
    v.key = m.keys[i];
    v.hits = c.hits;
    v.misses = c.misses;
    v.grazing_misses = c.grazing;
    v.co_misses = c.co_misses;
    v.last_observed_ns = c.last_ns;
    internal::PackedSurface part;
    const bool persistent = static_cast<double>(c.hits) >= cfg.persistent_hit_share * (c.hits + c.misses);
    if (persistent && c.co_misses >= min_mixed &&
        static_cast<double>(c.co_misses) >= cfg.min_mixed_share * static_cast<double>(c.hits) && m.part_of[i] >= 0) {
      // Mixed: the persistent part is the surface of the co-miss scans' points; points further
      // than static_part_sigma across it are dynamic.
      Vec3 mean;
      Mat3 a;
      if (internal::AcrossSurfaceInverse(m.parts[static_cast<size_t>(m.part_of[i])], cfg.resolution_m / 2,
                                         cfg.sigma_floor_m, &mean, &a, cfg.resolution_m / 10)) {
        part = internal::Pack(mean, a);
      }
    }
    if (part.valid) {
      v.dynamic = v.point_level = true;
      dynamic_value[i] = -2 - static_cast<int32_t>(impl->parts.size());
      impl->parts.push_back(part);
      ++mixed;
    } else if (c.misses >= cfg.min_misses && ratio_ok(c.misses, c.hits, cfg.min_miss_ratio)) {
      v.dynamic = true;
      ++seeds;
    }
  }
  // Hysteresis growth into non-mixed voxels: each round reads the previous round's labels.
  size_t grown = 0;
  auto acc = m.index->getConstAccessor();
  for (int it = 0; it < cfg.grow_iterations; ++it) {
    std::vector<uint8_t> was(n);
    for (size_t i = 0; i < n; ++i) was[i] = impl->voxels[i].dynamic && !impl->voxels[i].point_level ? 1 : 0;
    size_t added = 0;
    for (size_t i = 0; i < n; ++i) {
      DynamicVoxel& v = impl->voxels[i];
      const uint32_t all_misses = v.misses + v.grazing_misses;
      // Never into a persistently hit voxel: it is not an object's border.
      const bool persistent =
          static_cast<double>(v.hits) >= cfg.persistent_hit_share * (v.hits + v.misses + v.grazing_misses);
      if (v.dynamic || persistent || all_misses < cfg.grow_min_misses ||
          !ratio_ok(all_misses, v.hits, cfg.grow_min_miss_ratio)) {
        continue;
      }
      bool touches = false;
      for (int dx = -1; dx <= 1 && !touches; ++dx)
        for (int dy = -1; dy <= 1 && !touches; ++dy)
          for (int dz = -1; dz <= 1 && !touches; ++dz) {
            if (dx == 0 && dy == 0 && dz == 0) continue;
            const int32_t j = acc.getValue(openvdb::Coord(v.key.x() + dx, v.key.y() + dy, v.key.z() + dz));
            touches = j >= 0 && was[static_cast<size_t>(j)];
          }
      if (touches) {
        v.dynamic = v.grown = true;
        ++added;
      }
    }
    grown += added;
    if (added == 0) break;
  }
  impl->dynamic_index = openvdb::Int32Grid::create(-1);
  {
    auto dacc = impl->dynamic_index->getAccessor();
    for (size_t i = 0; i < n; ++i)
      if (impl->voxels[i].dynamic) dacc.setValue(ToCoord(impl->voxels[i].key), dynamic_value[i]);
  }
  impl->stats.voxels = n;
  impl->stats.dynamic_voxels = seeds + mixed + grown;
  impl->stats.grown_voxels = grown;
  impl->stats.mixed_voxels = mixed;
  impl->stats.surface_scans = m.surface_scans;
  impl->stats.ray_scans = m.ray_scans;
  return DynamicMap(std::move(impl));
}

}  // namespace hdmap::core
