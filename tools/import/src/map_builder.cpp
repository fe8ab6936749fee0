#include "hdmap/tools/import/map_builder.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <deque>
#include <map>

#include "file_util.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/core/geometry/ray_traversal.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/tile/frame_evidence.hpp"
#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/lidar_points.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "hdmap/tools/geoid_file.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/import/tile_accumulator.hpp"

namespace hdmap::tools {
namespace {

using core::Pose;
using core::Vec3;
constexpr double kDeg = M_PI / 180.0;

using Motion = core::VehicleMotion;
using storage::HasGnssFix;
using storage::MotionFromOdometry;

class Builder {
 public:
  Builder(const MapBuildConfig& c, std::string out_dir) : cfg_(c), out_dir_(std::move(out_dir)) {}

  Result<MapBuildSummary> Run(const std::string& log_path);

 private:
  Status Setup(const hdmap::v1::DriveLogHeader& header, const hdmap::v1::DriveLogFrame& first);
  // The frame's prior pose (GNSS/INS moved to the frame timestamp with `motion`, or the log's pose).
  Result<std::optional<Pose>> Prior(const hdmap::v1::DriveLogFrame& f, const Motion& motion) const;
  Status Process(const hdmap::v1::DriveLogFrame& f, const Pose& prior, const Motion& motion);
  // One pass over the log: the build (Process) or, after it, the evidence (Evidence, with the
  // poses the build used).
  Status Pass(const std::string& log_path, bool evidence_pass);
  // The frame's points (vehicle frame) as the build inserts them, before the pose.
  Status FramePointsForInsert(const hdmap::v1::DriveLogFrame& f, const Motion& motion, core::Points* pts,
                              storage::FramePointStats* stats);
  Status Evidence(const hdmap::v1::DriveLogFrame& f, const Pose& pose, const Motion& motion);

  MapBuildConfig cfg_;
  std::string out_dir_;
  MapBuildSummary sum_;
  storage::SensorRig rig_;
  std::optional<core::MapProjector> projector_;
  std::unique_ptr<MapDirWriter> writer_;
  std::unique_ptr<TileAccumulator> acc_;
  Pose T_corr_ = Pose::Identity();  // refined · prior⁻¹ of the last accepted refinement
  storage::LidarScan scan_;
  // Evidence pass: the poses of the build (one per used frame) and the evidence rule.
  std::vector<Pose> used_poses_;
  size_t evidence_frame_ = 0;
  std::optional<core::FrameEvidence> evidence_;
  // Refinement state: the last used poses (GNSS prediction) and the cached NDT target.
  std::optional<Pose> last_pose_, before_last_pose_;
  static constexpr size_t kGnssOffsetWindow = 20;
  std::deque<Vec3> gnss_offsets_;  // fix − prediction of the last frames (GNSS refinement)
  int64_t last_t_ns_ = 0, before_last_t_ns_ = 0;
  struct Target {
    std::vector<core::TileKey> keys;
    std::optional<core::NdtPyramid> pyramid;
    Vec3 built_at = Vec3::Zero();
    uint64_t built_frame = 0;
    size_t fine_cells = 0;
  } target_;
  Pose Predict(const hdmap::v1::DriveLogFrame& f, const Pose& prior);
  // The NDT target around `predicted` (nullptr if the map there is too thin).
  Result<const core::NdtPyramid*> TargetFor(const Pose& predicted, const core::Points& source);
};

Pose Builder::Predict(const hdmap::v1::DriveLogFrame& f, const Pose& prior) {
  if (sum_.pose_source != PoseSource::kGnss || !last_pose_) return T_corr_ * prior;
  const double dt = static_cast<double>(f.timestamp_ns() - last_t_ns_) * 1e-9;
  Pose predicted = prior;
  if (f.has_odometry() && dt > 0) {
    predicted = *last_pose_ * MotionFromOdometry(f, dt).delta;
  } else if (before_last_pose_ && last_t_ns_ > before_last_t_ns_ && dt > 0) {
    // Constant velocity: the last motion, scaled to this interval.
    const Motion m = core::MotionBetween(*before_last_pose_, *last_pose_,
                                         static_cast<double>(last_t_ns_ - before_last_t_ns_) * 1e-9);
    predicted = *last_pose_ * core::InterpolateMotion(m, dt / m.dt);
  }
  // Drift against GNSS, averaged over the last fixes so their white noise does not trigger it.
  gnss_offsets_.push_back(prior.translation() - predicted.translation());
  if (gnss_offsets_.size() > kGnssOffsetWindow) gnss_offsets_.pop_front();
  Vec3 mean = Vec3::Zero();
  for (const Vec3& o : gnss_offsets_) mean += o;
  mean /= static_cast<double>(gnss_offsets_.size());
  if (mean.norm() > cfg_.refine_config.max_gnss_deviation_m) {
    ++sum_.refine_reanchored;
    predicted.translation() += mean;  // by the average offset, not to one noisy fix
    gnss_offsets_.clear();
  }
  return predicted;
}

Result<const core::NdtPyramid*> Builder::TargetFor(const Pose& predicted, const core::Points& source) {
  const RefineConfig& rc = cfg_.refine_config;
  double min_x = INFINITY, min_y = INFINITY, max_x = -INFINITY, max_y = -INFINITY;
  for (const auto& p : source) {
    const Vec3 q = predicted * p;
    min_x = std::min(min_x, q.x()), max_x = std::max(max_x, q.x());
    min_y = std::min(min_y, q.y()), max_y = std::max(max_y, q.y());
  }
  const Vec3 c = predicted.translation();
  const double m = rc.map_margin_m, r = rc.map_radius_m;
  min_x = std::max(min_x - m, c.x() - r), max_x = std::min(max_x + m, c.x() + r);
  min_y = std::max(min_y - m, c.y() - r), max_y = std::min(max_y + m, c.y() + r);
  if (!(min_x <= max_x) || !(min_y <= max_y)) return static_cast<const core::NdtPyramid*>(nullptr);
  std::vector<core::TileKey> keys;
  for (const auto& k : core::TileGrid(cfg_.tiles.tile_size).KeysInBox(min_x, min_y, max_x, max_y)) {
    if (acc_->Exists(k)) keys.push_back(k);
  }
  if (keys.empty()) return static_cast<const core::NdtPyramid*>(nullptr);
  const bool fresh = target_.pyramid && keys == target_.keys && (c - target_.built_at).norm() < rc.rebuild_distance_m &&
                     sum_.frames_used - target_.built_frame < static_cast<uint64_t>(std::max(1, rc.rebuild_frames));
  if (!fresh) {
    HDMAP_ASSIGN_OR_RETURN(std::vector<const core::Tile*> tiles, acc_->TilesInBox(min_x, min_y, max_x, max_y));
    size_t finest = 0;
    for (size_t l = 1; l < cfg_.tiles.ndt_resolutions.size(); ++l) {
      if (cfg_.tiles.ndt_resolutions[l] < cfg_.tiles.ndt_resolutions[finest]) finest = l;
    }
    target_.fine_cells = 0;
    for (const auto* t : tiles) target_.fine_cells += t->NumCells(finest);
    target_.keys = keys;
    target_.built_at = c;
    target_.built_frame = sum_.frames_used;
    target_.pyramid.reset();
    if (target_.fine_cells >= rc.min_map_cells) {
      auto pyramid = NdtPyramidFromTiles(tiles);
      if (pyramid.ok()) target_.pyramid = std::move(*pyramid);  // else: no voxel has enough points yet
    }
    ++sum_.refine_target_builds;
  }
  return target_.pyramid ? &*target_.pyramid : nullptr;
}

core::FrameEvidenceConfig EvidenceConfigOf(const MapBuildConfig& c) {
  core::FrameEvidenceConfig e;
  e.resolution_m = c.tiles.evidence_resolution;
  e.min_range_m = c.min_range_m;
  e.max_range_m = c.evidence_max_range_m;
  e.skip_cells = c.evidence_skip_cells;
  e.hit_clearance_cells = c.evidence_hit_clearance_cells;
  return e;
}

Status CheckConfig(const MapBuildConfig& c) {
  HDMAP_RETURN_IF_ERROR(c.tiles.Validate().WithContext("tile config"));
  auto nonneg = [](double v) { return v >= 0 && std::isfinite(v); };
  if (!nonneg(c.min_range_m) || !nonneg(c.max_range_m) || !nonneg(c.voxel_m)) {
    return Status::InvalidArgument("ranges and voxel size must be finite and >= 0");
  }
  if (c.max_range_m > 0 && c.max_range_m <= c.min_range_m)
    return Status::InvalidArgument("max range must exceed min range");
  if (c.max_resident_tiles < 1) return Status::InvalidArgument("max resident tiles must be >= 1");
  if (c.max_frames == 0 || c.max_frames < -1) return Status::InvalidArgument("max frames must be -1 or > 0");
  if (c.evidence) HDMAP_RETURN_IF_ERROR(core::FrameEvidence::Validate(EvidenceConfigOf(c)));
  const RefineConfig& r = c.refine_config;
  if (!(r.source_voxel > 0) || !std::isfinite(r.source_voxel))
    return Status::InvalidArgument("refine voxel must be > 0");
  if (!(r.max_correction_m > 0) || !(r.max_correction_deg > 0) || !nonneg(r.map_margin_m)) {
    return Status::InvalidArgument("refine gate and margin must be > 0");
  }
  return Status::Ok();
}

Status Builder::Setup(const hdmap::v1::DriveLogHeader& header, const hdmap::v1::DriveLogFrame& first) {
  rig_ = storage::SensorRig::FromHeader(header);
  PoseSource src = cfg_.pose_source;
  if (src == PoseSource::kAuto) src = first.has_t_local_vehicle() ? PoseSource::kLog : PoseSource::kGnss;
  sum_.pose_source = src;
  core::ProjectorInfo info;  // Local
  if (src == PoseSource::kGnss) {
    if (cfg_.projector) {
      info = *cfg_.projector;
      if (info.projector_type == core::ProjectorType::kLocal) {
        return Status::InvalidArgument("GNSS poses need a geo-referenced projector, not Local");
      }
    } else {
      if (!HasGnssFix(first)) {
        return Status::InvalidArgument(
            "the first frame has no GNSS fix and INS attitude (and no T_local_vehicle); give a projector or a log with "
            "poses");
      }
      info.projector_type = core::ProjectorType::kLocalCartesian;
      info.map_origin = {first.gnss().latitude_deg(), first.gnss().longitude_deg(), first.gnss().height_m()};
    }
    HDMAP_ASSIGN_OR_RETURN(core::MapProjector p, CreateMapProjector(info, cfg_.geoid_pgm));
    projector_ = p;
    sum_.frame = "map (" + std::string(core::ProjectorTypeName(info.projector_type)) + ")";
  } else {
    if (cfg_.projector) info = *cfg_.projector;
    sum_.frame = header.local_frame();
  }
  sum_.projector = info;
  sum_.map_id = !cfg_.map_id.empty() ? cfg_.map_id : (!header.map_id().empty() ? header.map_id() : header.log_id());
  sum_.job_id = cfg_.job_id.empty() ? header.log_id() : cfg_.job_id;
  MapDirInfo mi;
  mi.map_id = sum_.map_id;
  mi.tiles = cfg_.tiles;
  mi.projector = info;
  mi.frame = sum_.frame;
  mi.source = !cfg_.source_text.empty() ? cfg_.source_text
                                        : "map build from log " + header.log_id() + " (" + PoseSourceName(src) +
                                              " poses" + (cfg_.refine ? ", NDT-refined" : "") + ")";
  MapDirWriterOptions wo;
  wo.overwrite = cfg_.overwrite;
  wo.sync = cfg_.sync;
  HDMAP_ASSIGN_OR_RETURN(writer_, MapDirWriter::Create(out_dir_, mi, wo));
  acc_ = std::make_unique<TileAccumulator>(writer_.get(), cfg_.max_resident_tiles);
  return Status::Ok();
}

Result<std::optional<Pose>> Builder::Prior(const hdmap::v1::DriveLogFrame& f, const Motion& motion) const {
  if (sum_.pose_source == PoseSource::kLog) {
    if (!f.has_t_local_vehicle()) {
      return Status::InvalidArgument("frame " + std::to_string(f.index()) +
                                     " has no T_local_vehicle (log poses were chosen from the first frame)");
    }
    return std::optional<Pose>(storage::PoseFromTransform(f.t_local_vehicle()));
  }
  if (!HasGnssFix(f)) return std::optional<Pose>();
  HDMAP_ASSIGN_OR_RETURN(Pose T, storage::GnssInsPose(f, *projector_, rig_, motion));
  return std::optional<Pose>(T);
}

Status Builder::FramePointsForInsert(const hdmap::v1::DriveLogFrame& f, const Motion& motion, core::Points* pts,
                                     storage::FramePointStats* stats) {
  storage::FramePointOptions po;
  po.min_range_m = cfg_.min_range_m;
  po.max_range_m = cfg_.max_range_m;
  po.deskew = cfg_.deskew;
  HDMAP_ASSIGN_OR_RETURN(*stats, storage::FramePoints(f, rig_, po, motion, pts, &scan_));
  if (cfg_.voxel_m > 0) *pts = core::VoxelDownsample(*pts, cfg_.voxel_m);
  return Status::Ok();
}

Status Builder::Evidence(const hdmap::v1::DriveLogFrame& f, const Pose& pose, const Motion& motion) {
  core::Points pts;
  storage::FramePointStats fs;
  HDMAP_RETURN_IF_ERROR(FramePointsForInsert(f, motion, &pts, &fs));
  const core::Points map_pts = core::Transformed(pose, pts);
  const auto sensor = rig_.T_vehicle_sensor.find(f.sensor_id());
  if (sensor == rig_.T_vehicle_sensor.end()) {
    return Status::InvalidArgument("frame " + std::to_string(f.index()) + ": unknown sensor id '" + f.sensor_id() +
                                   "'");
  }
  const Vec3 origin = pose * sensor->second.translation();
  auto obs = evidence_->Observe(map_pts, origin, f.timestamp_ns());
  if (!obs.ok()) return obs.status().WithContext("frame " + std::to_string(f.index()));
  sum_.evidence_rays += obs->rays;
  HDMAP_ASSIGN_OR_RETURN(size_t added, acc_->AddEvidence(obs->cells, cfg_.evidence_misses_near_points));
  sum_.evidence_hits += obs->hits;
  sum_.evidence_misses += added - obs->hits;
  return Status::Ok();
}

Status Builder::Process(const hdmap::v1::DriveLogFrame& f, const Pose& prior, const Motion& motion) {
  core::Points pts;
  storage::FramePointStats fs;
  HDMAP_RETURN_IF_ERROR(FramePointsForInsert(f, motion, &pts, &fs));
  sum_.points_read += fs.read;
  if (fs.deskewed) ++sum_.frames_deskewed;

  FramePose fp;
  fp.index = f.index();
  fp.timestamp_ns = f.timestamp_ns();
  fp.prior = prior;
  const Pose predicted = cfg_.refine ? Predict(f, prior) : prior;
  fp.pose = predicted;
  if (cfg_.refine && sum_.frames_used > 0 && !pts.empty()) {
    const RefineConfig& rc = cfg_.refine_config;
    const core::Points source = core::VoxelDownsample(pts, rc.source_voxel);
    HDMAP_ASSIGN_OR_RETURN(const core::NdtPyramid* target, TargetFor(predicted, source));
    if (target) {
      ++sum_.refine_attempted;
      fp.refined = true;
      HDMAP_ASSIGN_OR_RETURN(core::Alignment a, core::Align(*target, source, predicted, rc.ndt));
      fp.iterations = a.iterations;
      fp.nvtl = a.nvtl;
      const Pose corr = a.transform * predicted.inverse();
      const bool gate = corr.translation().norm() <= rc.max_correction_m &&
                        Eigen::AngleAxisd(corr.linear()).angle() <= rc.max_correction_deg * kDeg;
      if (a.converged && gate) {
        fp.pose = a.transform;
        fp.accepted = true;
        T_corr_ = a.transform * prior.inverse();
        ++sum_.refine_accepted;
      } else {
        ++sum_.refine_rejected;
      }
    }
  }
  before_last_pose_ = last_pose_;
  before_last_t_ns_ = last_t_ns_;
  last_pose_ = fp.pose;
  last_t_ns_ = f.timestamp_ns();
  sum_.max_prior_deviation_m =
      std::max(sum_.max_prior_deviation_m, (fp.pose.translation() - prior.translation()).norm());
  HDMAP_ASSIGN_OR_RETURN(size_t inserted, acc_->Insert(core::Transformed(fp.pose, pts), sum_.job_id));
  sum_.points_inserted += inserted;
  ++sum_.frames_used;
  if (cfg_.evidence) used_poses_.push_back(fp.pose);
  if (cfg_.keep_poses) sum_.poses.push_back(fp);
  return Status::Ok();
}

Status Builder::Pass(const std::string& log_path, bool evidence_pass) {
  HDMAP_ASSIGN_OR_RETURN(auto reader, storage::LogReader::Open(log_path));
  HDMAP_ASSIGN_OR_RETURN(hdmap::v1::DriveLogHeader header, reader->ReadHeader());
  storage::DriveLogValidator validator;
  HDMAP_RETURN_IF_ERROR(validator.CheckHeader(header).WithContext(log_path));

  // Frames are processed one behind the reader, so the next frame's pose can deskew this one.
  hdmap::v1::DriveLogFrame cur, next;
  HDMAP_ASSIGN_OR_RETURN(bool have, reader->Next(&cur));
  if (!have) return Status::InvalidArgument(log_path + ": the log has no frames");
  HDMAP_RETURN_IF_ERROR(validator.CheckFrame(cur).WithContext(log_path));
  if (!evidence_pass) HDMAP_RETURN_IF_ERROR(Setup(header, cur));
  Motion motion;
  const uint64_t limit = cfg_.max_frames < 0 ? UINT64_MAX : static_cast<uint64_t>(cfg_.max_frames);
  uint64_t read = 0;
  while (have && read < limit) {
    ++read;
    if (!evidence_pass) ++sum_.frames_read;
    HDMAP_ASSIGN_OR_RETURN(bool have_next, reader->Next(&next));
    if (have_next) HDMAP_RETURN_IF_ERROR(validator.CheckFrame(next).WithContext(log_path));
    motion = storage::FrameMotion(cur, have_next ? &next : nullptr, motion);
    HDMAP_ASSIGN_OR_RETURN(std::optional<Pose> prior, Prior(cur, motion));
    if (!prior) {
      if (!evidence_pass) ++sum_.frames_skipped;
    } else if (!evidence_pass) {
      HDMAP_RETURN_IF_ERROR(Process(cur, *prior, motion));
    } else {
      if (evidence_frame_ >= used_poses_.size())
        return Status::Internal(log_path + ": the log changed during the build");
      HDMAP_RETURN_IF_ERROR(Evidence(cur, used_poses_[evidence_frame_++], motion));
    }
    if (!have_next) break;
    std::swap(cur, next);
  }
  return Status::Ok();
}

Result<MapBuildSummary> Builder::Run(const std::string& log_path) {
  const auto t0 = std::chrono::steady_clock::now();
  HDMAP_RETURN_IF_ERROR(CheckConfig(cfg_));
  sum_.map_dir = out_dir_;
  HDMAP_RETURN_IF_ERROR(Pass(log_path, false));
  if (sum_.frames_used == 0) return Status::InvalidArgument(log_path + ": no frame had a usable pose (no GNSS fix)");
  if (cfg_.evidence) {
    const auto te = std::chrono::steady_clock::now();
    HDMAP_ASSIGN_OR_RETURN(core::FrameEvidence rule, core::FrameEvidence::Create(EvidenceConfigOf(cfg_)));
    evidence_.emplace(std::move(rule));
    HDMAP_RETURN_IF_ERROR(Pass(log_path, true));
    if (evidence_frame_ != used_poses_.size()) return Status::Internal(log_path + ": the log changed during the build");
    used_poses_ = {};
    evidence_.reset();
    sum_.evidence_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - te).count();
  }
  HDMAP_RETURN_IF_ERROR(acc_->Flush());
  // Cell counts per layer, reading tiles back as needed (bounded memory).
  sum_.cells_per_layer.assign(cfg_.tiles.ndt_resolutions.size(), 0);
  sum_.peak_resident_tiles = acc_->peak_resident_tiles();
  sum_.tile_spills = acc_->spills();
  sum_.tile_reloads = acc_->reloads();
  acc_.reset();  // drops the resident tiles
  HDMAP_RETURN_IF_ERROR(writer_->Finish());
  HDMAP_ASSIGN_OR_RETURN(MapDir dir, MapDir::Open(out_dir_));
  for (const auto& e : dir.tiles()) {
    HDMAP_ASSIGN_OR_RETURN(core::Tile t, dir.LoadTile(e.key));
    for (size_t l = 0; l < t.num_layers(); ++l) sum_.cells_per_layer[l] += t.NumCells(l);
    sum_.evidence_cells += t.NumEvidence();
    sum_.tile_bytes += e.bytes;
  }
  sum_.tiles = dir.tiles().size();
  sum_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return std::move(sum_);
}

}  // namespace

Result<PoseSource> ParsePoseSource(const std::string& name) {
  if (name == "auto") return PoseSource::kAuto;
  if (name == "log") return PoseSource::kLog;
  if (name == "gnss") return PoseSource::kGnss;
  return Status::InvalidArgument("pose source must be auto, log or gnss, not '" + name + "'");
}

const char* PoseSourceName(PoseSource s) {
  switch (s) {
    case PoseSource::kAuto:
      return "auto";
    case PoseSource::kLog:
      return "log";
    case PoseSource::kGnss:
      return "gnss";
  }
  return "?";
}

Result<MapBuildSummary> BuildMapFromLog(const std::string& log_path, const std::string& out_dir,
                                        const MapBuildConfig& config) {
  Builder b(config, out_dir);
  return b.Run(log_path);
}

std::vector<StampedPose> UsedPoses(const MapBuildSummary& summary) {
  std::vector<StampedPose> out;
  out.reserve(summary.poses.size());
  for (const auto& p : summary.poses) {
    StampedPose s;
    s.has_time = true;
    s.t_ns = p.timestamp_ns;
    s.t_s = static_cast<double>(p.timestamp_ns) * 1e-9;
    s.T = p.pose;
    out.push_back(s);
  }
  return out;
}

}  // namespace hdmap::tools
