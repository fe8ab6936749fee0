#include "hdmap/workers/pipeline.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <thread>

#include <tbb/parallel_pipeline.h>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "hdmap/workers/tile_cache.hpp"
#include "region_codec.hpp"

namespace hdmap::workers {

using core::Pose;
using core::Vec3;
namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr double kMinMotionDt = 0.02;

// tiles[key] += tile (moved in when the key is new).
Status MergeTileInto(const core::TileKey& key, core::Tile tile, std::map<core::TileKey, core::Tile>* tiles) {
  auto it = tiles->find(key);
  if (it == tiles->end()) {
    tiles->emplace(key, std::move(tile));
    return Status::Ok();
  }
  return it->second.Merge(tile);
}

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

hdmap::v1::Transform ToTransform(const Pose& T) {
  hdmap::v1::Transform t;
  const Eigen::Matrix4d m = T.matrix();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) t.add_m(m(r, c));
  return t;
}

storage::ChangeType ToStoreType(core::ChangeType t) {
  switch (t) {
    case core::ChangeType::kRemoved:
      return storage::ChangeType::kRemoved;
    case core::ChangeType::kChanged:
      return storage::ChangeType::kChanged;
    default:
      return storage::ChangeType::kAdded;
  }
}

// One accepted frame, as pass 1 registered it: passes 2 and 3 recompute its points from the log
// with the same pose, so nothing but poses is kept between passes.
struct AcceptedFrame {
  uint64_t index = 0;
  int64_t stamp_ns = 0;
  Pose pose = Pose::Identity();
  core::FrameQuality quality;
};

// Streams the frames of a log with their motion estimate (towards the next frame's GNSS pose is
// too noisy: wheel odometry, else nothing) and validates every message.
class FrameStream {
 public:
  static Result<FrameStream> Open(const std::string& path) {
    FrameStream s;
    HDMAP_ASSIGN_OR_RETURN(s.reader_, storage::LogReader::Open(path));
    HDMAP_ASSIGN_OR_RETURN(s.header_, s.reader_->ReadHeader());
    HDMAP_RETURN_IF_ERROR(s.validator_.CheckHeader(s.header_).WithContext(path));
    s.rig_ = storage::SensorRig::FromHeader(s.header_);
    s.path_ = path;
    return s;
  }
  // False at the end of the log.
  Result<bool> Next(hdmap::v1::DriveLogFrame* f) {
    HDMAP_ASSIGN_OR_RETURN(bool have, reader_->Next(f));
    if (have) HDMAP_RETURN_IF_ERROR(validator_.CheckFrame(*f).WithContext(path_));
    return have;
  }
  const hdmap::v1::DriveLogHeader& header() const { return header_; }
  const storage::SensorRig& rig() const { return rig_; }

 private:
  std::unique_ptr<storage::LogReader> reader_;
  hdmap::v1::DriveLogHeader header_;
  storage::DriveLogValidator validator_;
  storage::SensorRig rig_;
  std::string path_;
};

class Pipeline {
 public:
  Pipeline(const PipelineInput& in, const PipelineConfig& cfg, const ProgressFn& progress)
      : in_(in), cfg_(cfg), progress_(progress), grid_(in.map.tile_config.tile_size) {}

  Result<PipelineOutput> Run();

 private:
  Status Report(const std::string& stage, uint64_t done, uint64_t total) {
    if (!progress_) return Status::Ok();
    storage::JobProgress p;
    p.stage = stage;
    p.frames_done = done;
    p.frames_total = total;
    const double elapsed = MsSince(t_start_) / 1000.0;
    // Four passes of comparable cost per frame (register, dynamic, change+merge, update ~0).
    const double stage_index = stage == "register" ? 0 : stage == "dynamic" ? 1 : stage == "change" ? 2 : 3;
    const double frac = total > 0 ? (stage_index + static_cast<double>(done) / static_cast<double>(total)) / 3.0 : 0.0;
    p.eta_s = frac > 0.01 ? std::max(0.0, elapsed / frac - elapsed) : 0.0;
    return progress_(p);
  }
  // Streams the log through three stages: read (serial, in log order) → prepare (up to
  // FramesInFlight() frames at once on the TBB pool: decoding, deskew, downsampling, transforms;
  // it must touch no shared mutable state) → consume (serial, in log order: the accumulators).
  // With `accepted_only`, only the frames pass 1 accepted reach prepare/consume (`af` set);
  // otherwise every frame does (`af` null). Progress is reported under `stage`. Returns the
  // number of frames read; the first error stops the stream and is returned instead. The consumers see frames in log
  // order whatever the thread timing, so results do not depend on it.
  template <class Prepared>
  struct StreamItem {
    hdmap::v1::DriveLogFrame frame;
    const AcceptedFrame* af = nullptr;
    uint64_t n = 0;  // frames read so far, this one included
    Result<Prepared> prepared = Status::Internal("not prepared");
  };
  template <class Prepared, class PrepareFn, class ConsumeFn>
  Result<uint64_t> StreamFrames(const std::string& stage, bool accepted_only, PrepareFn&& prepare,
                                ConsumeFn&& consume) {
    HDMAP_ASSIGN_OR_RETURN(FrameStream stream, FrameStream::Open(log_path_));
    using Item = std::shared_ptr<StreamItem<Prepared>>;
    Status first_error;
    std::mutex error_mu;
    std::atomic<bool> failed{false};
    auto fail = [&](const Status& e) {
      std::lock_guard<std::mutex> lock(error_mu);
      if (!failed.load()) first_error = e;
      failed = true;
    };
    uint64_t n = 0;
    const storage::SensorRig& rig = stream.rig();
    tbb::parallel_pipeline(
        FramesInFlight(),
        tbb::make_filter<void, Item>(tbb::filter_mode::serial_in_order, [&](tbb::flow_control& fc) -> Item {
          auto item = std::make_shared<StreamItem<Prepared>>();
          auto have = failed.load() ? Result<bool>(false) : stream.Next(&item->frame);
          if (!have.ok()) fail(have.status());
          if (!have.ok() || !*have) {
            fc.stop();
            return nullptr;
          }
          item->n = ++n;
          if (accepted_only) {
            auto it = accepted_by_index_.find(item->frame.index());
            // Not accepted: passed through for the progress report only.
            if (it != accepted_by_index_.end()) item->af = &accepted_[it->second];
          }
          return item;
        }) & tbb::make_filter<Item, Item>(tbb::filter_mode::parallel, [&](Item item) -> Item {
          if (!failed.load() && (!accepted_only || item->af)) {
            item->prepared = prepare(item->frame, rig, item->af);
          }
          return item;
        }) & tbb::make_filter<Item, void>(tbb::filter_mode::serial_in_order, [&](Item item) {
          if (failed.load()) return;
          Status s;
          if (!accepted_only || item->af) {
            s = item->prepared.ok() ? consume(item->frame, rig, item->af, std::move(*item->prepared))
                                    : item->prepared.status();
          }
          if (s.ok() && item->n % 10 == 0) s = Report(stage, item->n, accepted_only ? frames_total_ : 0);
          if (!s.ok()) fail(s);
        }));
    if (failed.load()) {
      std::lock_guard<std::mutex> lock(error_mu);
      return first_error;
    }
    return n;
  }
  size_t FramesInFlight() const {
    const int t = cfg_.num_threads > 0 ? cfg_.num_threads : static_cast<int>(std::thread::hardware_concurrency());
    return t <= 1 ? 1 : static_cast<size_t>(2 * t);
  }
  Status PassRegister();
  Status PassDynamic();
  Status PassChange();
  Result<PipelineOutput> Update();
  Status LoadLedger();
  // The frame's points in the vehicle frame, downsampled for the work after registration.
  // With `labels` and `full`: when the frame carries truth labels, its full-resolution points and
  // their labels (for ScoreLabels; otherwise both are left empty). Thread-safe (const).
  Result<core::Points> WorkPoints(const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig,
                                  const storage::VehicleMotion& motion, std::vector<uint8_t>* labels = nullptr,
                                  core::Points* full = nullptr) const;
  // Truth scoring of the dynamic filter on one frame's labelled full-resolution points (map frame
  // via `pose`). Thread-safe (const): the counts go to `tally`.
  struct LabelTally {
    uint64_t labelled_static = 0, labelled_dynamic = 0, static_kept = 0, dynamic_removed = 0;
  };
  LabelTally ScoreLabels(const Pose& pose, const core::Points& full, const std::vector<uint8_t>& labels) const {
    LabelTally t;
    if (labels.empty()) return t;
    const std::vector<uint8_t> dynamic = dynamic_->DynamicMask(core::Transformed(pose, full));
    for (size_t i = 0; i < labels.size() && i < full.size(); ++i) {
      if (labels[i] != 1 && labels[i] != 2) continue;
      const bool dyn = dynamic[i] != 0;
      if (labels[i] == 1) {
        ++t.labelled_static;
        t.static_kept += !dyn;
      } else {
        ++t.labelled_dynamic;
        t.dynamic_removed += dyn;
      }
    }
    return t;
  }
  storage::VehicleMotion MotionOf(const hdmap::v1::DriveLogFrame& f) const {
    return storage::MotionFromOdometry(f, 0.1);  // a frame spans one revolution (10 Hz)
  }
  Vec3 SensorOrigin(const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const Pose& pose) const {
    auto it = rig.T_vehicle_sensor.find(f.sensor_id());
    return pose * (it == rig.T_vehicle_sensor.end() ? Vec3(Vec3::Zero()) : Vec3(it->second.translation()));
  }
  Result<const core::NdtPyramid*> TargetAround(const Pose& predicted);

  const PipelineInput& in_;
  PipelineConfig cfg_;
  const ProgressFn& progress_;
  core::TileGrid grid_;
  std::string log_path_;
  std::optional<TileCache> cache_;
  std::chrono::steady_clock::time_point t_start_ = std::chrono::steady_clock::now();
  PipelineStats st_;
  hdmap::v1::JobResult result_;
  std::vector<AcceptedFrame> accepted_;
  std::map<uint64_t, size_t> accepted_by_index_;
  uint64_t frames_total_ = 0;
  std::optional<core::DynamicAccumulator> dyn_;
  std::optional<core::DynamicMap> dynamic_;
  std::optional<core::ChangeAccumulator> change_;
  std::map<core::TileKey, core::Tile> delta_;  // the log's static points per tile
  std::optional<core::ChangeLedger> ledger_;
  std::map<uint64_t, storage::ChangeRegion> stored_;  // by ledger id
  std::map<uint64_t, RegionPayload> payloads_;
  struct Target {
    std::vector<core::TileKey> keys;
    std::optional<core::NdtPyramid> pyramid;
  } target_;
};

Result<core::Points> Pipeline::WorkPoints(const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig,
                                          const storage::VehicleMotion& motion, std::vector<uint8_t>* labels,
                                          core::Points* full) const {
  storage::FramePointOptions po;
  po.min_range_m = cfg_.registration.min_range_m;
  po.max_range_m = cfg_.registration.max_range_m;
  // Per-thread scratch: the full-resolution points (a few MB) are only an intermediate here, and a
  // fresh buffer per frame is page-faulted in every time.
  thread_local core::Points pts;
  thread_local storage::LidarScan scratch;
  HDMAP_ASSIGN_OR_RETURN(storage::FramePointStats fs, storage::FramePoints(f, rig, po, motion, &pts, &scratch, labels));
  (void)fs;
  if (labels && full && std::any_of(labels->begin(), labels->end(), [](uint8_t l) { return l != 0; })) {
    *full = pts;  // scored by ScoreLabels
  } else if (labels) {
    labels->clear();
  }
  if (cfg_.work_voxel_m > 0) return core::VoxelDownsample(pts, cfg_.work_voxel_m);
  return pts;
}

Result<const core::NdtPyramid*> Pipeline::TargetAround(const Pose& predicted) {
  const Vec3 c = predicted.translation();
  const double r = cfg_.registration.map_radius_m;
  std::vector<core::TileKey> keys;
  for (const auto& k : grid_.KeysInBox(c.x() - r, c.y() - r, c.x() + r, c.y() + r)) {
    if (cache_->Exists(k)) keys.push_back(k);
  }
  if (keys == target_.keys) return target_.pyramid ? &*target_.pyramid : nullptr;
  target_.keys = keys;
  target_.pyramid.reset();
  if (keys.empty()) return static_cast<const core::NdtPyramid*>(nullptr);
  std::vector<std::shared_ptr<const core::Tile>> held;
  std::vector<const core::Tile*> tiles;
  size_t finest = 0;
  const auto& res = in_.map.tile_config.ndt_resolutions;
  for (size_t l = 1; l < res.size(); ++l) {
    if (res[l] < res[finest]) finest = l;
  }
  size_t fine_cells = 0;
  for (const auto& k : keys) {
    HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> t, cache_->Get(k));
    if (!t) continue;
    fine_cells += t->NumCells(finest);
    tiles.push_back(t.get());
    held.push_back(std::move(t));
  }
  if (fine_cells < cfg_.registration.min_map_cells) return static_cast<const core::NdtPyramid*>(nullptr);
  auto pyramid = core::NdtPyramidFromTiles(tiles);
  if (pyramid.ok()) target_.pyramid = std::move(*pyramid);
  return target_.pyramid ? &*target_.pyramid : nullptr;
}

Status Pipeline::PassRegister() {
  const auto t0 = std::chrono::steady_clock::now();
  const RegistrationConfig& rc = cfg_.registration;
  core::NdtConfig ndt = rc.ndt;
  ndt.num_threads = cfg_.num_threads;
  std::optional<Pose> last_pose, before_last_pose;
  int64_t last_t = 0, before_last_t = 0;
  int rejected_in_row = 0;
  core::DynamicConfig dc = cfg_.dynamic;
  dc.num_threads = cfg_.num_threads;
  HDMAP_ASSIGN_OR_RETURN(core::DynamicAccumulator dyn, core::DynamicAccumulator::Create(dc));
  dyn_.emplace(std::move(dyn));
  // Prepared ahead, in parallel: the GNSS/INS prior, the work points and the alignment source.
  struct RegFrame {
    std::optional<Pose> prior;
    core::Points pts_full, source;
  };
  auto prepare = [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig,
                     const AcceptedFrame*) -> Result<RegFrame> {
    RegFrame r;
    if (storage::HasGnssFix(f)) {
      auto p = storage::GnssInsPose(f, in_.projector, rig);
      if (p.ok()) r.prior = *p;
    }
    HDMAP_ASSIGN_OR_RETURN(r.pts_full, WorkPoints(f, rig, MotionOf(f)));
    r.source = core::VoxelDownsample(r.pts_full, rc.source_voxel_m);
    return r;
  };
  // In log order: prediction, alignment, acceptance, the dynamic filter's surfaces.
  auto consume = [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const AcceptedFrame*,
                     RegFrame&& r) -> Status {
    hdmap::v1::FrameQuality* fq = result_.add_frames();
    fq->set_index(f.index());
    fq->set_timestamp_ns(f.timestamp_ns());
    auto reject = [&](const std::string& why) {
      fq->set_accepted(false), fq->set_reject_reason(why);
      ++rejected_in_row;
    };
    const std::optional<Pose>& prior = r.prior;
    // Prediction: the previous pose moved by odometry (or constant velocity), pulled back to the
    // GNSS prior when it drifted too far from it.
    std::optional<Pose> predicted;
    if (rejected_in_row >= rc.reset_after_rejections) last_pose.reset(), before_last_pose.reset();
    const double dt = last_pose ? static_cast<double>(f.timestamp_ns() - last_t) * 1e-9 : 0.0;
    const bool bootstrap = !(last_pose && dt > 0);
    if (!bootstrap) {
      storage::VehicleMotion m = storage::MotionFromOdometry(f, dt);
      if (!m.valid && before_last_pose && last_t - before_last_t > 0) {
        const storage::VehicleMotion cv =
            storage::MotionBetween(*before_last_pose, *last_pose, static_cast<double>(last_t - before_last_t) * 1e-9);
        m.delta = storage::InterpolateMotion(cv, dt / cv.dt);
        m.valid = true;
      }
      predicted = *last_pose * (m.valid ? m.delta : Pose::Identity());
      if (prior && (predicted->translation() - prior->translation()).norm() > rc.max_gnss_deviation_m) {
        predicted = prior;
      }
    } else {
      predicted = prior;
    }
    if (!predicted) {
      reject("no_gnss");
      return Status::Ok();
    }
    const core::Points& pts_full = r.pts_full;
    st_.points_read += pts_full.size();
    if (r.source.size() < 50) {
      reject("too_few_points");
      return Status::Ok();
    }
    HDMAP_ASSIGN_OR_RETURN(const core::NdtPyramid* target, TargetAround(*predicted));
    if (!target) {
      reject("no_map");
      return Status::Ok();
    }
    auto aligned = core::Align(*target, r.source, *predicted, ndt);
    if (!aligned.ok()) {
      reject("alignment_error: " + aligned.status().message());
      return Status::Ok();
    }
    if (bootstrap) {
      // The best-explained of a grid of starts around the prior (RegistrationConfig::bootstrap_*).
      for (int ix = -rc.bootstrap_steps; ix <= rc.bootstrap_steps; ++ix) {
        for (int iy = -rc.bootstrap_steps; iy <= rc.bootstrap_steps; ++iy) {
          if (ix == 0 && iy == 0) continue;
          Pose start = *predicted;
          start.translate(Vec3(ix * rc.bootstrap_step_m, iy * rc.bootstrap_step_m, 0.0));  // vehicle frame
          auto other = core::Align(*target, r.source, start, ndt);
          if (!other.ok() || !other->converged) continue;
          if (!aligned->converged || other->nvtl > aligned->nvtl) aligned = std::move(other);
        }
      }
      if (rc.bootstrap_steps > 0) ++st_.bootstrap_frames;
    }
    const core::Alignment& a = *aligned;
    *fq->mutable_t_map_vehicle() = ToTransform(a.transform);
    fq->set_nvtl(a.nvtl);
    fq->set_transform_probability(a.transform_probability);
    for (int r = 0; r < 6; ++r)
      for (int c = 0; c < 6; ++c) fq->add_covariance(a.covariance(r, c));
    fq->set_degenerate(a.degenerate);
    const Pose corr = a.transform * predicted->inverse();
    if (!a.converged) {
      reject(std::string("not_converged: ") + core::StopReasonName(a.reason));
    } else if (corr.translation().norm() > (bootstrap ? rc.max_bootstrap_correction_m : rc.max_correction_m) ||
               Eigen::AngleAxisd(corr.linear()).angle() > rc.max_correction_deg * kDeg) {
      reject("correction_too_large");
    } else if (a.nvtl < rc.min_nvtl) {
      reject("low_nvtl");
    } else {
      fq->set_accepted(true);
      rejected_in_row = 0;
      AcceptedFrame af;
      af.index = f.index();
      af.stamp_ns = f.timestamp_ns();
      af.pose = a.transform;
      af.quality = core::FrameQualityFromAlignment(a);
      accepted_by_index_[af.index] = accepted_.size();
      accepted_.push_back(af);
      HDMAP_RETURN_IF_ERROR(
          dyn_->AddSurfaceScan(core::Transformed(a.transform, pts_full), SensorOrigin(f, rig, a.transform)));
      before_last_pose = last_pose;
      before_last_t = last_t;
      last_pose = a.transform;
      last_t = f.timestamp_ns();
    }
    return Status::Ok();
  };
  HDMAP_ASSIGN_OR_RETURN(const uint64_t n, StreamFrames<RegFrame>("register", false, prepare, consume));
  frames_total_ = n;
  st_.frames_total = n;
  st_.frames_accepted = accepted_.size();
  st_.frames_rejected = n - accepted_.size();
  st_.ms_register = MsSince(t0);
  if (n == 0) return Status::FailedPrecondition("the log has no frames");
  const double ratio = static_cast<double>(accepted_.size()) / static_cast<double>(n);
  if (ratio < rc.min_accepted_ratio) {
    std::map<std::string, int> reasons;
    for (const auto& q : result_.frames()) {
      if (!q.accepted()) ++reasons[q.reject_reason().substr(0, q.reject_reason().find(':'))];
    }
    std::string why;
    for (const auto& [r, c] : reasons) why += (why.empty() ? "" : ", ") + r + " " + std::to_string(c);
    return Status::FailedPrecondition("only " + std::to_string(accepted_.size()) + " of " + std::to_string(n) +
                                      " frames registered against the map (needs " +
                                      std::to_string(static_cast<int>(rc.min_accepted_ratio * 100)) +
                                      "%); rejected: " + why);
  }
  return Status::Ok();
}

Status Pipeline::PassDynamic() {
  const auto t0 = std::chrono::steady_clock::now();
  struct RayFrame {
    core::Points map_pts;
    Vec3 origin;
  };
  HDMAP_RETURN_IF_ERROR(
      StreamFrames<RayFrame>(
          "dynamic", true,
          [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig,
              const AcceptedFrame* af) -> Result<RayFrame> {
            HDMAP_ASSIGN_OR_RETURN(core::Points pts, WorkPoints(f, rig, MotionOf(f)));
            return RayFrame{core::Transformed(af->pose, pts), SensorOrigin(f, rig, af->pose)};
          },
          [&](const hdmap::v1::DriveLogFrame&, const storage::SensorRig&, const AcceptedFrame* af,
              RayFrame&& r) -> Status { return dyn_->AddRayScan(r.map_pts, r.origin, af->stamp_ns).status(); })
          .status());
  dynamic_.emplace(dyn_->Classify());
  dyn_.reset();
  st_.ms_dynamic = MsSince(t0);
  return Status::Ok();
}

Status Pipeline::PassChange() {
  const auto t0 = std::chrono::steady_clock::now();
  core::ChangeConfig cc = cfg_.change;
  cc.num_threads = cfg_.num_threads;
  cc.resolution = in_.map.tile_config.evidence_resolution;
  HDMAP_ASSIGN_OR_RETURN(core::ChangeAccumulator acc, core::ChangeAccumulator::Create(cc));
  // Every tile within reach of an accepted frame, empty where the map has none.
  std::set<core::TileKey> keys;
  const double reach = cc.max_range + in_.map.tile_config.tile_size;
  for (const auto& af : accepted_) {
    const Vec3 c = af.pose.translation();
    for (const auto& k : grid_.KeysInBox(c.x() - reach, c.y() - reach, c.x() + reach, c.y() + reach)) keys.insert(k);
  }
  for (const auto& k : keys) {
    HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> t, cache_->Get(k));
    HDMAP_RETURN_IF_ERROR(acc.AddMapTile(t ? *t : core::Tile(k, in_.map.tile_config)));
  }
  HDMAP_RETURN_IF_ERROR(acc.SeedCells(dynamic_->StaticVoxelCentres()));
  HDMAP_RETURN_IF_ERROR(LoadLedger());
  const core::Points tracked = ledger_->TrackedCellCentres();
  if (!tracked.empty()) HDMAP_RETURN_IF_ERROR(acc.SeedCells(tracked));
  change_.emplace(std::move(acc));
  // Prepared in parallel: the work points in the map frame, split by the dynamic filter (and the
  // truth scoring of that split when the log carries labels).
  struct ChangeFrame {
    core::Points kept, removed;
    Vec3 origin;
    LabelTally tally;
    std::map<core::TileKey, core::Tile> delta;  // kept, in tiles: merged into delta_ in log order
  };
  HDMAP_RETURN_IF_ERROR(
      StreamFrames<ChangeFrame>(
          "change", true,
          [&](const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig,
              const AcceptedFrame* af) -> Result<ChangeFrame> {
            ChangeFrame c;
            std::vector<uint8_t> labels;
            core::Points full;
            HDMAP_ASSIGN_OR_RETURN(core::Points pts, WorkPoints(f, rig, MotionOf(f), &labels, &full));
            if (cfg_.remove_dynamic) c.tally = ScoreLabels(af->pose, full, labels);
            core::Points map_pts = core::Transformed(af->pose, pts);
            c.kept = cfg_.remove_dynamic ? dynamic_->RemoveDynamic(map_pts, &c.removed) : std::move(map_pts);
            c.origin = SensorOrigin(f, rig, af->pose);
            core::InsertIntoTiles(c.kept, in_.job_id, in_.map.tile_config, &c.delta);
            return c;
          },
          [&](const hdmap::v1::DriveLogFrame&, const storage::SensorRig&, const AcceptedFrame* af,
              ChangeFrame&& c) -> Status {
            st_.labelled_static += c.tally.labelled_static;
            st_.labelled_dynamic += c.tally.labelled_dynamic;
            st_.static_kept += c.tally.static_kept;
            st_.dynamic_removed += c.tally.dynamic_removed;
            st_.points_dynamic += c.removed.size();
            // The points dynamic removal took out still mark their cells as occupied (not as evidence).
            HDMAP_RETURN_IF_ERROR(change_->AddFrame(c.kept, c.origin, af->stamp_ns, af->quality, &c.removed).status());
            for (auto& [k, t] : c.delta) HDMAP_RETURN_IF_ERROR(MergeTileInto(k, std::move(t), &delta_));
            return Status::Ok();
          })
          .status());
  st_.ms_change = MsSince(t0);
  if (st_.labelled_static > 0) st_.dynamic_sa = double(st_.static_kept) / double(st_.labelled_static);
  if (st_.labelled_dynamic > 0) st_.dynamic_da = double(st_.dynamic_removed) / double(st_.labelled_dynamic);
  return Status::Ok();
}

Result<PipelineOutput> Pipeline::Run() {
  if (in_.map.map_id.empty()) return Status::InvalidArgument("pipeline: no map");
  HDMAP_RETURN_IF_ERROR(cfg_.Validate());
  HDMAP_ASSIGN_OR_RETURN(bool applied, in_.stores.tiles->IsJobApplied(in_.map.map_id, in_.job_id));
  if (applied) {
    PipelineOutput out;
    out.stats.already_applied = true;
    out.result.set_summary_json(out.stats.ToJson());
    return out;
  }
  HDMAP_ASSIGN_OR_RETURN(log_path_, in_.stores.logs->LogPath(in_.log_id));
  HDMAP_ASSIGN_OR_RETURN(TileCache cache, TileCache::Open(in_.stores.tiles, in_.map, cfg_.tile_cache_bytes));
  cache_.emplace(std::move(cache));
  if (cache_->versions().empty()) {
    return Status::FailedPrecondition("map " + in_.map.map_id + " has no tiles yet: import a base map first");
  }
  HDMAP_RETURN_IF_ERROR(Report("register", 0, 0));
  HDMAP_RETURN_IF_ERROR(PassRegister());
  HDMAP_RETURN_IF_ERROR(Report("dynamic", 0, frames_total_));
  HDMAP_RETURN_IF_ERROR(PassDynamic());
  HDMAP_RETURN_IF_ERROR(Report("change", 0, frames_total_));
  HDMAP_RETURN_IF_ERROR(PassChange());
  HDMAP_RETURN_IF_ERROR(Report("update", frames_total_, frames_total_));
  return Update();
}

// NDT voxel keys in VoxelKeyLess order.
using KeySet = std::set<core::VoxelKey, bool (*)(const core::VoxelKey&, const core::VoxelKey&)>;

// The NDT keys (per layer) of the voxels that contain any of `cells` (evidence resolution).
std::vector<KeySet> NdtKeysOfCells(const std::vector<core::TrackedRegion::CellLogs>& cells, double evidence_res,
                                   const std::vector<double>& layers) {
  std::vector<KeySet> out;
  for (double r : layers) {
    out.emplace_back(&core::VoxelKeyLess);
    for (const auto& c : cells) out.back().insert(core::KeyOfPoint(core::VoxelCentre(c.key, evidence_res), r));
  }
  return out;
}

// Moves the statistics of `tile`'s NDT voxels listed in `keys` into `*taken` (same key and
// config; created on first use) and removes them from `tile`. Returns whether anything moved.
Result<bool> TakeCells(core::Tile* tile, const std::vector<KeySet>& keys, std::optional<core::Tile>* taken) {
  core::Tile minus(tile->key(), tile->config());
  bool any = false;
  for (size_t l = 0; l < tile->num_layers() && l < keys.size(); ++l) {
    const double r = tile->config().ndt_resolutions[l];
    for (const auto& k : keys[l]) {
      if (!tile->Owns(k, r)) continue;
      const core::VoxelStats* s = tile->FindStats(l, k);
      if (!s || s->count == 0) continue;
      HDMAP_RETURN_IF_ERROR(minus.AddStats(l, k, *s));
      any = true;
    }
  }
  if (!any) return false;
  HDMAP_RETURN_IF_ERROR(tile->Subtract(minus));
  if (taken) {
    if (!*taken) taken->emplace(tile->key(), tile->config());
    HDMAP_RETURN_IF_ERROR((*taken)->Merge(minus));
  }
  return true;
}

using RemovalMap = std::map<core::TileKey, std::vector<const core::TrackedRegion*>>;

// A tile write's blobs: the exact copy of record and the compact profile clients fetch.
Status EncodeBothProfiles(const core::Tile& t, const std::string& map_id, storage::TileWrite* w) {
  codec::EncodeOptions eo;
  eo.map_id = map_id;
  eo.profile = codec::Profile::kExact;
  HDMAP_ASSIGN_OR_RETURN(w->exact_blob, codec::EncodeTile(t, eo));
  eo.profile = codec::Profile::kCompact;
  HDMAP_ASSIGN_OR_RETURN(w->compact_blob, codec::EncodeTile(t, eo));
  return Status::Ok();
}

// The tile writes of one commit: for each key, the map tile (from the job's snapshot) minus the
// old surface in `removals`' cells, plus the `delta` and `added` statistics and the `evidence`
// counts, encoded in both profiles. `points_merged` grows by the delta's points.
Result<std::vector<storage::TileWrite>> BuildTileWrites(
    TileCache& cache, const core::TileConfig& tc, const std::string& map_id, const std::set<core::TileKey>& keys,
    const std::map<core::TileKey, core::Tile>& delta, const std::map<core::TileKey, core::Tile>& added,
    const RemovalMap& removals, const std::map<core::TileKey, std::vector<core::KeyedEvidence>>& evidence,
    uint64_t* points_merged) {
  const double eres = tc.evidence_resolution;
  std::vector<storage::TileWrite> out;
  for (const auto& k : keys) {
    HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> base, cache.Get(k));
    core::Tile t = base ? *base : core::Tile(k, tc);
    auto rit = removals.find(k);
    if (rit != removals.end()) {
      for (const core::TrackedRegion* r : rit->second) {
        HDMAP_RETURN_IF_ERROR(TakeCells(&t, NdtKeysOfCells(r->cells, eres, tc.ndt_resolutions), nullptr).status());
      }
    }
    auto dit = delta.find(k);
    if (dit != delta.end()) {
      for (const auto& c : dit->second.SortedCells(0)) *points_merged += c.stats.count;
      HDMAP_RETURN_IF_ERROR(t.Merge(dit->second));
    }
    auto ait = added.find(k);
    if (ait != added.end()) HDMAP_RETURN_IF_ERROR(t.Merge(ait->second));
    auto eit = evidence.find(k);
    if (eit != evidence.end()) {
      for (const auto& e : eit->second) {
        if (t.Owns(e.key, eres)) HDMAP_RETURN_IF_ERROR(t.AddEvidence(e.key, e.cell));
      }
    }
    storage::TileWrite w;
    w.key = k;
    w.base_version = cache.VersionOf(k);
    HDMAP_RETURN_IF_ERROR(EncodeBothProfiles(t, map_id, &w));
    out.push_back(std::move(w));
  }
  return out;
}

// Commits `commit`; when another job committed one of its tiles since the job's snapshot
// (ABORTED from the store: the writes carry their base versions), takes a fresh snapshot,
// rebuilds the writes with `build` and tries again, so concurrent jobs never lose each other's
// contribution (the deltas are sums: rebuilding on the newer tiles is exact).
constexpr int kCommitAttempts = 8;
using BuildWritesFn = std::function<Result<std::vector<storage::TileWrite>>(TileCache&)>;
Result<uint64_t> CommitRebuilding(const PipelineInput& in, size_t cache_bytes, storage::JobCommit* commit,
                                  const BuildWritesFn& build) {
  Result<uint64_t> r = in.stores.tiles->CommitJob(*commit);
  for (int attempt = 1; attempt < kCommitAttempts && !r.ok() && r.status().code() == StatusCode::kAborted; ++attempt) {
    HDMAP_ASSIGN_OR_RETURN(TileCache fresh, TileCache::Open(in.stores.tiles, in.map, cache_bytes));
    HDMAP_ASSIGN_OR_RETURN(commit->tiles, build(fresh));
    r = in.stores.tiles->CommitJob(*commit);
  }
  if (!r.ok() && r.status().code() == StatusCode::kAborted) {
    // Not a lost lease (which would leave the job to another worker): the job fails naming it.
    return Status::Unavailable("tile commit kept conflicting with other jobs after " + std::to_string(kCommitAttempts) +
                               " attempts: " + r.status().message());
  }
  return r;
}

// Applying a region: its held evidence joins `added` and, unless it is an addition, its cells'
// old surface is removed. Marks the payload applied and empties its held evidence.
Status CollectApplication(const core::TrackedRegion& r, std::map<core::TileKey, core::Tile> held, double eres,
                          const core::TileGrid& grid, RegionPayload* pl, std::map<core::TileKey, core::Tile>* added,
                          RemovalMap* removals) {
  for (auto& [k, t] : held) HDMAP_RETURN_IF_ERROR(MergeTileInto(k, std::move(t), added));
  if (r.type != core::ChangeType::kAdded) {
    for (const auto& c : r.cells) {
      const Vec3 centre = core::VoxelCentre(c.key, eres);
      (*removals)[grid.KeyOf(centre)].push_back(&r);
    }
  }
  pl->applied = true;
  pl->held_tiles.clear();
  return Status::Ok();
}

Result<std::map<core::TileKey, core::Tile>> DecodeHeld(const RegionPayload& pl) {
  std::map<core::TileKey, core::Tile> held;
  for (const auto& [k, blob] : pl.held_tiles) {
    auto d = codec::DecodeTile(blob);
    if (!d.ok()) return d.status().WithContext("held evidence of region " + std::to_string(pl.region.id));
    held.emplace(k, std::move(d->tile));
  }
  return held;
}

Status Pipeline::LoadLedger() {
  storage::ReportFilter rf;
  rf.map_id = in_.map.map_id;
  rf.limit = 10000;
  HDMAP_ASSIGN_OR_RETURN(std::vector<storage::ChangeRegion> stored, in_.stores.reports->ListRegions(rf));
  std::vector<core::TrackedRegion> tracked;
  std::set<std::string> logs;
  uint64_t next_id = 1;
  for (auto& s : stored) {
    if (s.review == storage::ReviewState::kRejected) continue;  // discarded by an engineer
    auto p = DecodeRegionPayload(s.held_evidence);
    if (!p.ok()) return p.status().WithContext("region " + s.region_id);
    next_id = std::max(next_id, p->region.id + 1);
    for (const auto& l : p->region.supporting_logs) logs.insert(l);
    for (const auto& l : p->region.contradicting_logs) logs.insert(l);
    tracked.push_back(p->region);
    stored_[p->region.id] = std::move(s);
    payloads_[p->region.id] = std::move(*p);
  }
  std::sort(tracked.begin(), tracked.end(), [](const auto& a, const auto& b) { return a.id < b.id; });
  core::LedgerConfig lc = cfg_.ledger;
  lc.confirm_logs = std::max<uint32_t>(1, in_.map.confirmations_k);
  HDMAP_ASSIGN_OR_RETURN(core::ChangeLedger ledger, core::ChangeLedger::FromRegions(
                                                        lc, in_.map.tile_config.evidence_resolution, std::move(tracked),
                                                        std::vector<std::string>(logs.begin(), logs.end()), next_id));
  ledger_.emplace(std::move(ledger));
  return Status::Ok();
}

Result<PipelineOutput> Pipeline::Update() {
  const auto t0 = std::chrono::steady_clock::now();
  const core::TileConfig& tc = in_.map.tile_config;
  const double eres = tc.evidence_resolution;
  const core::ChangeMask mask = change_->Finish();
  HDMAP_ASSIGN_OR_RETURN(std::vector<core::ChangeRegion> detections, core::ClusterChanges(mask, cfg_.cluster));
  HDMAP_ASSIGN_OR_RETURN(core::LedgerUpdate upd, ledger_->AddLog(in_.log_id, detections, &mask));
  st_.regions_created = upd.created.size();
  st_.regions_updated = upd.updated.size();
  st_.regions_confirmed = upd.confirmed.size();
  std::map<uint64_t, const core::ChangeRegion*> detection_of;
  for (size_t i = 0; i < upd.region_of_detection.size() && i < detections.size(); ++i) {
    detection_of[upd.region_of_detection[i]] = &detections[i];
  }
  std::set<uint64_t> touched(upd.created.begin(), upd.created.end());
  touched.insert(upd.updated.begin(), upd.updated.end());
  touched.insert(upd.confirmed.begin(), upd.confirmed.end());
  touched.insert(upd.contradicted.begin(), upd.contradicted.end());
  const bool auto_merge = in_.map.review_policy == storage::ReviewPolicy::kAutoMerge;

  // Per region the log saw: hold its static evidence aside until the region is applied.
  std::map<core::TileKey, core::Tile> applied_add;  // held evidence being applied
  RemovalMap removals;                              // old surface to remove
  // Evidence cells of regions that stay held: this log's hit/miss counts there are held aside too
  // (merged, the map would show the unconfirmed surface to the next drives' change detection).
  KeySet held_cells(&core::VoxelKeyLess);
  for (uint64_t id : touched) {
    const core::TrackedRegion* r = ledger_->Find(id);
    if (!r || r->status == core::RegionStatus::kDismissed) continue;
    RegionPayload& pl = payloads_[id];
    const bool was_applied = pl.applied;
    pl.region = *r;
    if (was_applied) continue;  // the map already shows the change: this log's points merge normally
    const auto keys = NdtKeysOfCells(r->cells, eres, tc.ndt_resolutions);
    HDMAP_ASSIGN_OR_RETURN(auto held, DecodeHeld(pl));
    for (auto& [k, dt] : delta_) {
      std::optional<core::Tile> taken;
      HDMAP_ASSIGN_OR_RETURN(bool moved, TakeCells(&dt, keys, &taken));
      if (!moved) continue;
      for (size_t l = 0; l < taken->num_layers(); ++l) {
        for (const auto& c : taken->SortedCells(l)) st_.points_held += l == 0 ? c.stats.count : 0;
      }
      HDMAP_RETURN_IF_ERROR(MergeTileInto(k, std::move(*taken), &held));
    }
    // Applied once confirmed: at once under auto-merge, or when an engineer accepted it before.
    auto sit = stored_.find(id);
    const bool accepted = sit != stored_.end() && sit->second.review == storage::ReviewState::kAccepted;
    if (r->status == core::RegionStatus::kConfirmed && (auto_merge || accepted)) {
      HDMAP_RETURN_IF_ERROR(CollectApplication(*r, std::move(held), eres, grid_, &pl, &applied_add, &removals));
      held.clear();
      ++st_.regions_applied;
    }
    if (!pl.applied) {
      for (const auto& c : r->cells) held_cells.insert(c.key);
    }
    pl.held_tiles.clear();
    for (const auto& [k, t] : held) {
      codec::EncodeOptions eo;
      eo.profile = codec::Profile::kExact;
      eo.map_id = in_.map.map_id;
      HDMAP_ASSIGN_OR_RETURN(pl.held_tiles[k], codec::EncodeTile(t, eo));
    }
  }

  // New tile versions: map tile − removed surface + the log's static delta + applied held
  // evidence + the log's evidence counts.
  std::map<core::TileKey, std::vector<core::KeyedEvidence>> evidence;
  for (const auto& e : mask.EvidenceDelta()) {
    if (held_cells.count(e.key)) continue;
    const Vec3 centre = core::VoxelCentre(e.key, eres);
    evidence[grid_.KeyOf(centre)].push_back(e);
  }
  std::set<core::TileKey> keys;
  for (const auto& [k, t] : delta_) {
    if (t.NumCells(0) > 0) keys.insert(k);
  }
  for (const auto& [k, t] : applied_add) keys.insert(k);
  for (const auto& [k, r] : removals) keys.insert(k);
  for (const auto& [k, e] : evidence) keys.insert(k);
  storage::JobCommit commit;
  commit.map_id = in_.map.map_id;
  commit.job_id = in_.job_id;
  HDMAP_ASSIGN_OR_RETURN(commit.tiles, BuildTileWrites(*cache_, tc, in_.map.map_id, keys, delta_, applied_add, removals,
                                                       evidence, &st_.points_merged));
  st_.tiles_updated = commit.tiles.size();

  // The report: every region this log created, updated, confirmed or contradicted.
  storage::ChangeReport report;
  report.map_id = in_.map.map_id;
  report.job_id = in_.job_id;
  report.created_ns =
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  const double cell_volume = eres * eres * eres;
  std::vector<core::VoxelKey> changed_cells;
  for (uint64_t id : touched) {
    const core::TrackedRegion* r = ledger_->Find(id);
    if (!r) continue;
    storage::ChangeRegion cr;
    auto sit = stored_.find(id);
    if (sit != stored_.end()) cr = sit->second;
    cr.region_id = sit != stored_.end() ? sit->second.region_id : "reg-" + std::to_string(id);
    cr.map_id = in_.map.map_id;
    cr.type = ToStoreType(r->type);
    cr.bbox_min = r->bbox_min;
    cr.bbox_max = r->bbox_max;
    cr.volume_m3 = static_cast<double>(r->cells.size()) * cell_volume;
    cr.confidence = std::clamp(r->confidence, 0.0, 1.0);
    Vec3 centroid = Vec3::Zero();
    std::set<core::TileKey> tiles;
    for (const auto& c : r->cells) {
      const Vec3 centre = core::VoxelCentre(c.key, eres);
      centroid += centre;
      tiles.insert(grid_.KeyOf(centre));
    }
    if (!r->cells.empty()) centroid /= static_cast<double>(r->cells.size());
    auto geo = in_.projector.Reverse(centroid);
    if (geo.ok()) cr.centroid_lat_deg = geo->lat_deg, cr.centroid_lon_deg = geo->lon_deg;
    cr.tiles.assign(tiles.begin(), tiles.end());
    auto det = detection_of.find(id);
    if (det != detection_of.end()) {
      cr.supporting_frames = std::max(cr.supporting_frames, det->second->supporting_frames);
      if (std::find(cr.job_ids.begin(), cr.job_ids.end(), in_.job_id) == cr.job_ids.end()) {
        cr.job_ids.push_back(in_.job_id);
      }
    }
    cr.supporting_logs = static_cast<uint32_t>(r->supporting_logs.size());
    cr.state = r->status == core::RegionStatus::kConfirmed ? storage::RegionState::kConfirmed
                                                           : storage::RegionState::kCandidate;
    cr.first_seen_ns = r->first_seen_ns;
    cr.last_seen_ns = r->last_seen_ns;
    cr.held_evidence = EncodeRegionPayload(payloads_[id]);
    if (det != detection_of.end()) {
      for (const auto& c : r->cells) changed_cells.push_back(c.key);
    }
    report.regions.push_back(std::move(cr));
  }
  st_.ms_update = MsSince(t0);
  st_.tile_cache_loads = cache_->loads();
  st_.tile_cache_evictions = cache_->evictions();
  st_.tile_cache_peak_bytes = cache_->peak_bytes();
  report.summary_json = st_.ToJson();
  PipelineOutput out;
  out.regions = report.regions;
  std::sort(changed_cells.begin(), changed_cells.end(), core::VoxelKeyLess);
  changed_cells.erase(std::unique(changed_cells.begin(), changed_cells.end()), changed_cells.end());
  out.changed_cells = std::move(changed_cells);
  out.mask = mask;
  commit.report = std::move(report);
  HDMAP_ASSIGN_OR_RETURN(
      uint64_t map_version, CommitRebuilding(in_, cfg_.tile_cache_bytes, &commit, [&](TileCache& fresh) {
        uint64_t merged = 0;
        return BuildTileWrites(fresh, tc, in_.map.map_id, keys, delta_, applied_add, removals, evidence, &merged);
      }));
  st_.map_version = map_version;
  st_.report_id = "rep:" + in_.map.map_id + ":" + in_.job_id;
  result_.set_frames_total(st_.frames_total);
  result_.set_frames_accepted(st_.frames_accepted);
  result_.set_frames_rejected(st_.frames_rejected);
  result_.set_report_id(st_.report_id);
  result_.set_map_version(map_version);
  result_.set_tiles_updated(static_cast<uint32_t>(st_.tiles_updated));
  result_.set_summary_json(st_.ToJson());
  out.result = std::move(result_);
  out.stats = st_;
  return out;
}
}  // namespace

Status RegistrationConfig::Validate() const {
  auto pos = [](double v) { return std::isfinite(v) && v > 0; };
  if (!pos(source_voxel_m) || !pos(map_radius_m) || !pos(max_correction_m) || !pos(max_correction_deg) ||
      !pos(max_gnss_deviation_m) || !(min_range_m >= 0) || !(max_range_m > min_range_m)) {
    return Status::InvalidArgument("registration config: sizes, ranges and gates must be positive and finite");
  }
  if (!(min_accepted_ratio >= 0 && min_accepted_ratio <= 1) || !std::isfinite(min_nvtl)) {
    return Status::InvalidArgument("registration config: min_accepted_ratio in [0, 1], finite min_nvtl");
  }
  if (!pos(bootstrap_step_m) || bootstrap_steps < 0 || bootstrap_steps > 5 || !pos(max_bootstrap_correction_m) ||
      reset_after_rejections < 1) {
    return Status::InvalidArgument(
        "registration config: bootstrap_step_m and max_bootstrap_correction_m > 0, bootstrap_steps in [0, 5], "
        "reset_after_rejections >= 1");
  }
  return Status::Ok();
}

Status PipelineConfig::Validate() const {
  HDMAP_RETURN_IF_ERROR(registration.Validate());
  if (!(work_voxel_m >= 0) || !std::isfinite(work_voxel_m)) {
    return Status::InvalidArgument("pipeline config: work_voxel_m must be >= 0");
  }
  HDMAP_RETURN_IF_ERROR(dynamic.Validate());
  HDMAP_RETURN_IF_ERROR(change.Validate());
  if (tile_cache_bytes == 0) return Status::InvalidArgument("pipeline config: tile_cache_bytes must be > 0");
  return Status::Ok();
}

std::string PipelineStats::ToJson() const {
  std::ostringstream o;
  o << "{\"frames_total\":" << frames_total << ",\"frames_accepted\":" << frames_accepted
    << ",\"frames_rejected\":" << frames_rejected << ",\"bootstrap_frames\":" << bootstrap_frames
    << ",\"points_read\":" << points_read << ",\"points_dynamic\":" << points_dynamic
    << ",\"points_merged\":" << points_merged << ",\"points_held\":" << points_held
    << ",\"tiles_updated\":" << tiles_updated << ",\"regions_created\":" << regions_created
    << ",\"regions_updated\":" << regions_updated << ",\"regions_confirmed\":" << regions_confirmed
    << ",\"regions_applied\":" << regions_applied << ",\"tile_cache_loads\":" << tile_cache_loads
    << ",\"tile_cache_evictions\":" << tile_cache_evictions << ",\"tile_cache_peak_bytes\":" << tile_cache_peak_bytes
    << ",\"labelled_static\":" << labelled_static << ",\"labelled_dynamic\":" << labelled_dynamic
    << ",\"dynamic_sa\":" << dynamic_sa << ",\"dynamic_da\":" << dynamic_da
    << ",\"already_applied\":" << (already_applied ? "true" : "false") << ",\"stage_ms\":{\"register\":" << ms_register
    << ",\"dynamic\":" << ms_dynamic << ",\"change\":" << ms_change << ",\"update\":" << ms_update << "}}";
  return o.str();
}

Result<PipelineOutput> ApplyReviewedRegion(const PipelineInput& input, const std::string& region_id,
                                           const PipelineConfig& config) {
  PipelineOutput out;
  HDMAP_ASSIGN_OR_RETURN(bool done, input.stores.tiles->IsJobApplied(input.map.map_id, input.job_id));
  HDMAP_ASSIGN_OR_RETURN(storage::ChangeRegion region, input.stores.reports->GetRegion(input.map.map_id, region_id));
  if (region.review != storage::ReviewState::kAccepted) {
    return Status::FailedPrecondition("region " + region_id + " is not accepted");
  }
  if (region.state != storage::RegionState::kConfirmed) {
    return Status::FailedPrecondition("region " + region_id +
                                      " is accepted but not confirmed yet: the drive that confirms it applies it");
  }
  HDMAP_ASSIGN_OR_RETURN(RegionPayload pl, DecodeRegionPayload(region.held_evidence));
  if (done || pl.applied) {
    out.stats.already_applied = true;
    out.result.set_summary_json(out.stats.ToJson());
    return out;
  }
  const auto t0 = std::chrono::steady_clock::now();
  HDMAP_ASSIGN_OR_RETURN(TileCache cache, TileCache::Open(input.stores.tiles, input.map, config.tile_cache_bytes));
  const core::TileConfig& tc = input.map.tile_config;
  const core::TileGrid grid(tc.tile_size);
  HDMAP_ASSIGN_OR_RETURN(auto held, DecodeHeld(pl));
  const core::TrackedRegion tracked = pl.region;
  std::map<core::TileKey, core::Tile> added;
  RemovalMap removals;
  HDMAP_RETURN_IF_ERROR(
      CollectApplication(tracked, std::move(held), tc.evidence_resolution, grid, &pl, &added, &removals));
  std::set<core::TileKey> keys;
  for (const auto& [k, t] : added) keys.insert(k);
  for (const auto& [k, r] : removals) keys.insert(k);
  storage::JobCommit commit;
  commit.map_id = input.map.map_id;
  commit.job_id = input.job_id;
  uint64_t merged = 0;
  HDMAP_ASSIGN_OR_RETURN(commit.tiles,
                         BuildTileWrites(cache, tc, input.map.map_id, keys, {}, added, removals, {}, &merged));
  region.held_evidence = EncodeRegionPayload(pl);
  storage::ChangeReport report;
  report.map_id = input.map.map_id;
  report.job_id = input.job_id;
  report.created_ns =
      std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  report.regions.push_back(region);
  out.stats.regions_applied = 1;
  out.stats.tiles_updated = commit.tiles.size();
  out.stats.ms_update = MsSince(t0);
  report.summary_json = out.stats.ToJson();
  commit.report = std::move(report);
  HDMAP_ASSIGN_OR_RETURN(uint64_t map_version,
                         CommitRebuilding(input, config.tile_cache_bytes, &commit, [&](TileCache& fresh) {
                           uint64_t m = 0;
                           return BuildTileWrites(fresh, tc, input.map.map_id, keys, {}, added, removals, {}, &m);
                         }));
  out.stats.map_version = map_version;
  out.stats.report_id = "rep:" + input.map.map_id + ":" + input.job_id;
  out.result.set_report_id(out.stats.report_id);
  out.result.set_map_version(map_version);
  out.result.set_tiles_updated(static_cast<uint32_t>(out.stats.tiles_updated));
  out.result.set_summary_json(out.stats.ToJson());
  out.regions.push_back(region);
  return out;
}

namespace {

// A tile version's content as a Tile (an empty tile for a deletion marker or version 0).
Result<core::Tile> TileAtVersion(const PipelineInput& in, core::TileKey key, uint64_t version) {
  const core::TileConfig& tc = in.map.tile_config;
  if (version == 0) return core::Tile(key, tc);
  HDMAP_ASSIGN_OR_RETURN(storage::TileVersionInfo info, in.stores.tiles->GetTileInfo(in.map.map_id, key, version));
  if (info.deleted) return core::Tile(key, tc);
  HDMAP_ASSIGN_OR_RETURN(std::string blob, in.stores.tiles->ReadTileBlob(in.map.map_id, key, version, 1));
  auto d = codec::DecodeTile(blob);
  if (!d.ok()) {
    return Status::DataLoss("tile (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) + ") v" +
                            std::to_string(version) + ": " + d.status().message());
  }
  return std::move(d->tile);
}

bool IsEmptyTile(const core::Tile& t) {
  for (size_t l = 0; l < t.num_layers(); ++l) {
    if (t.NumCells(l) > 0) return false;
  }
  return t.NumEvidence() == 0 && t.provenance().empty();
}

}  // namespace

Result<PipelineOutput> RevertJob(const PipelineInput& input, const std::string& target_job_id,
                                 const PipelineConfig& config) {
  PipelineOutput out;
  HDMAP_ASSIGN_OR_RETURN(bool done, input.stores.tiles->IsJobApplied(input.map.map_id, input.job_id));
  if (done) {
    out.stats.already_applied = true;
    out.result.set_summary_json(out.stats.ToJson());
    return out;
  }
  if (target_job_id == input.job_id) return Status::InvalidArgument("a job cannot revert itself");
  auto written = input.stores.tiles->JobTiles(input.map.map_id, target_job_id);
  if (!written.ok()) {
    if (written.status().code() == StatusCode::kNotFound) {
      return Status::FailedPrecondition("nothing to revert: " + written.status().message());
    }
    return written.status();
  }
  const auto t0 = std::chrono::steady_clock::now();
  // The target's contribution per tile is (its version − the version before it); the new tile is
  // the latest one plus the version before minus the target's version. Both are loaded once;
  // only the latest tiles are re-read when another job commits in between.
  struct Contribution {
    core::TileKey key;
    core::Tile before, after;
  };
  std::vector<Contribution> contributions;
  for (const storage::TileVersionInfo& v : *written) {
    HDMAP_ASSIGN_OR_RETURN(core::Tile before, TileAtVersion(input, v.key, v.version - 1));
    HDMAP_ASSIGN_OR_RETURN(core::Tile after, TileAtVersion(input, v.key, v.version));
    contributions.push_back({v.key, std::move(before), std::move(after)});
  }
  auto build = [&](TileCache& cache) -> Result<std::vector<storage::TileWrite>> {
    std::vector<storage::TileWrite> writes;
    for (const Contribution& c : contributions) {
      HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<const core::Tile> latest, cache.Get(c.key));
      core::Tile t = latest ? *latest : core::Tile(c.key, input.map.tile_config);
      HDMAP_RETURN_IF_ERROR(t.Merge(c.before));
      if (Status s = t.Subtract(c.after); !s.ok()) {
        return Status::FailedPrecondition("cannot revert job " + target_job_id + " in tile (" +
                                          std::to_string(c.key.ix) + ", " + std::to_string(c.key.iy) +
                                          "): a later job removed part of what it contributed (" + s.message() +
                                          "); revert the later jobs first");
      }
      storage::TileWrite w;
      w.key = c.key;
      w.base_version = cache.VersionOf(c.key);
      if (IsEmptyTile(t)) {
        if (!latest) continue;  // nothing there, nothing to write
        w.deleted = true;
      } else {
        HDMAP_RETURN_IF_ERROR(EncodeBothProfiles(t, input.map.map_id, &w));
      }
      writes.push_back(std::move(w));
    }
    return writes;
  };
  HDMAP_ASSIGN_OR_RETURN(TileCache cache, TileCache::Open(input.stores.tiles, input.map, config.tile_cache_bytes));
  storage::JobCommit commit;
  commit.map_id = input.map.map_id;
  commit.job_id = input.job_id;
  HDMAP_ASSIGN_OR_RETURN(commit.tiles, build(cache));
  HDMAP_ASSIGN_OR_RETURN(uint64_t map_version, CommitRebuilding(input, config.tile_cache_bytes, &commit, build));
  out.stats.tiles_updated = commit.tiles.size();
  out.stats.map_version = map_version;
  out.stats.ms_update = MsSince(t0);
  out.result.set_map_version(map_version);
  out.result.set_tiles_updated(static_cast<uint32_t>(out.stats.tiles_updated));
  out.result.set_summary_json(out.stats.ToJson());
  return out;
}

Result<PipelineOutput> RunPipeline(const PipelineInput& input, const PipelineConfig& config,
                                   const ProgressFn& progress) {
  Pipeline p(input, config, progress);
  return p.Run();
}

}  // namespace hdmap::workers
