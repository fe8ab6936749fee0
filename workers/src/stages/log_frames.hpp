// Reading a drive log for the stages: the validated frame stream, the parallel read → prepare →
// consume pipeline over it, and a frame's work points. Internal to hdmap_workers.
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <thread>

#include <tbb/parallel_pipeline.h>

#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "stages.hpp"

namespace hdmap::workers::stages {

/// The frames of a log, each validated (storage::DriveLogValidator) as it is read, with the
/// vehicle's motion during each (storage::FrameMotion: the stream reads one frame ahead).
class FrameStream {
 public:
  static Result<FrameStream> Open(const std::string& path);
  /// False at the end of the log. `motion` (optional): the motion during `*f`.
  Result<bool> Next(hdmap::v1::DriveLogFrame* f, core::VehicleMotion* motion = nullptr);
  const storage::SensorRig& rig() const { return rig_; }

 private:
  Result<bool> ReadValidated(hdmap::v1::DriveLogFrame* f);

  std::unique_ptr<storage::LogReader> reader_;
  hdmap::v1::DriveLogHeader header_;
  storage::DriveLogValidator validator_;
  storage::SensorRig rig_;
  std::string path_;
  hdmap::v1::DriveLogFrame ahead_;  // the frame Next returns next (read by Open, then one ahead)
  bool have_ahead_ = false;
  core::VehicleMotion last_motion_;
};

/// Frames in flight in StreamFrames: 2 per thread (1 single-threaded).
size_t FramesInFlight(int num_threads);

/// A frame's points in the vehicle frame (range-gated by the registration config, deskewed with
/// `motion`, the frame's FrameMotion), downsampled to work_voxel_m. With `labels`: the kept
/// points' truth labels too, and in `*full` the full-resolution points when any label is set
/// (else both empty). Thread-safe.
Result<core::Points> WorkPoints(const PipelineConfig& cfg, const hdmap::v1::DriveLogFrame& f,
                                const storage::SensorRig& rig, const core::VehicleMotion& motion,
                                std::vector<uint8_t>* labels = nullptr, core::Points* full = nullptr);

/// Where the frame's sensor was, in the map frame, for a vehicle at `pose`.
core::Vec3 SensorOrigin(const hdmap::v1::DriveLogFrame& f, const storage::SensorRig& rig, const core::Pose& pose);

/// Streams the log through read (serial, in log order) → prepare (up to FramesInFlight frames at
/// once on the TBB pool; it must touch no shared mutable state) → consume (serial, in log order).
/// With `accepted` set, only the frames registration accepted are prepared and consumed (the
/// others are read for the progress report only), and `af` is their AcceptedFrame; without, every
/// frame is, with `af` null. Progress goes out every 10 frames as (stage, n, total). Returns the
/// number of frames read; the first error stops the stream and is returned instead. Consumers
/// see frames in log order whatever the thread timing, so results do not depend on it.
///   prepare: (const DriveLogFrame&, const SensorRig&, const AcceptedFrame*, const VehicleMotion&)
///            → Result<Prepared>   (the motion: FrameStream's, for WorkPoints and GnssInsPose)
///   consume: (const DriveLogFrame&, const SensorRig&, const AcceptedFrame*, Prepared&&) → Status
template <class Prepared, class PrepareFn, class ConsumeFn>
Result<uint64_t> StreamFrames(const JobContext& ctx, const std::string& stage, const RegisteredLog* accepted,
                              uint64_t total, PrepareFn&& prepare, ConsumeFn&& consume) {
  struct Item {
    hdmap::v1::DriveLogFrame frame;
    const AcceptedFrame* af = nullptr;
    core::VehicleMotion motion;
    uint64_t n = 0;  // frames read so far, this one included
    Result<Prepared> prepared = Status::Internal("not prepared");
  };
  HDMAP_ASSIGN_OR_RETURN(FrameStream stream, FrameStream::Open(ctx.log_path));
  using ItemPtr = std::shared_ptr<Item>;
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
  const bool accepted_only = accepted != nullptr;
  tbb::parallel_pipeline(
      FramesInFlight(ctx.cfg.num_threads),
      tbb::make_filter<void, ItemPtr>(tbb::filter_mode::serial_in_order, [&](tbb::flow_control& fc) -> ItemPtr {
        auto item = std::make_shared<Item>();
        auto have = failed.load() ? Result<bool>(false) : stream.Next(&item->frame, &item->motion);
        if (!have.ok()) fail(have.status());
        if (!have.ok() || !*have) {
          fc.stop();
          return nullptr;
        }
        item->n = ++n;
        if (accepted_only) item->af = accepted->Find(item->frame.index());
        return item;
      }) & tbb::make_filter<ItemPtr, ItemPtr>(tbb::filter_mode::parallel, [&](ItemPtr item) -> ItemPtr {
        if (!failed.load() && (!accepted_only || item->af)) {
          item->prepared = prepare(item->frame, rig, item->af, item->motion);
        }
        return item;
      }) & tbb::make_filter<ItemPtr, void>(tbb::filter_mode::serial_in_order, [&](ItemPtr item) {
        if (failed.load()) return;
        Status s;
        if (!accepted_only || item->af) {
          s = item->prepared.ok() ? consume(item->frame, rig, item->af, std::move(*item->prepared))
                                  : item->prepared.status();
        }
        if (s.ok() && item->n % 10 == 0) s = ctx.progress.Report(stage, item->n, total);
        if (!s.ok()) fail(s);
      }));
  if (failed.load()) {
    std::lock_guard<std::mutex> lock(error_mu);
    return first_error;
  }
  return n;
}

}  // namespace hdmap::workers::stages
