/// @file worker.hpp
/// @brief The job loop: lease a job from the JobQueue, run it by its kind (RunPipeline for a
/// drive log, ApplyReviewedRegion, RevertJob), heart-beat progress while it runs, and finish it (succeeded with its
/// JobResult, failed with the reason, or cancelled). hdmapd runs `workers.threads` of these in-process (the default
/// deployment); the same class serves a separate worker process over a shared store.
///
/// Failure semantics: a pipeline error fails the job with the error's message (and the per-frame
/// result so far when registration ran), never leaves a partial map (the pipeline commits
/// atomically at its end). A lost lease (ABORTED from Heartbeat) stops the run without Finish:
/// the job belongs to whoever leased it again. A cancel request (CANCELLED from Heartbeat)
/// stops the run and finishes the job as cancelled.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "hdmap/workers/pipeline.hpp"

namespace hdmap::workers {

/// The map's geo-referencing from its stored settings.
using ProjectorFn = std::function<Result<core::MapProjector>(const storage::MapInfo&)>;
/// The one ProjectorFn of hdmapd's and hdmap-worker's workers: MapInfo.projector_yaml parsed
/// (storage::ParseProjectorInfoYaml) into a MapProjector.
ProjectorFn StoredProjector();

struct WorkerConfig {
  std::string worker_id = "worker";  ///< lease owner name (unique per worker)
  int64_t lease_ms = 120'000;        ///< a lease lasts this long without a heartbeat
  int64_t heartbeat_ms = 2'000;      ///< heartbeats (and progress) at most this often
  int64_t idle_poll_ms = 200;        ///< when the queue is empty, look again after this
  PipelineConfig pipeline;
  /// Score the dynamic filter against the logs' truth labels (TruthLabelScorer) and add the
  /// figures to each drive-log job's summary: for simulator logs (the demo, evaluations).
  bool score_truth_labels = false;
  /// One structured line per job event, `key=value` pairs (docs/workers.md, "Worker processes"):
  /// `event=job_leased`, `event=stage_done` (with the stage's `ms`), `event=job_succeeded`,
  /// `event=job_failed` (with its `reason`), `event=job_cancelled`, `event=job_released`. Null:
  /// silent. Called from the worker's thread.
  std::function<void(const std::string&)> log_line;
};

/// What RunOnce did.
struct WorkerRun {
  bool leased = false;  ///< false: the queue had nothing to do
  std::string job_id;
  storage::JobState final_state = storage::JobState::kQueued;
  std::string error;
};

class Worker {
 public:
  Worker(storage::Stores stores, ProjectorFn projector, WorkerConfig config);
  ~Worker();  ///< Stop()
  Worker(const Worker&) = delete;
  Worker& operator=(const Worker&) = delete;

  /// Leases and runs one job (blocking). Errors: only the store's (lease or finish failed).
  Result<WorkerRun> RunOnce();
  /// Runs RunOnce in a background thread until Stop().
  void Start();
  /// Stops the background thread after its current job step: a running job stops at its next
  /// progress report and is released (JobQueue::Release: queued again for any worker at once;
  /// nothing of it was committed). Idempotent.
  void Stop();

 private:
  void Loop();
  storage::Stores stores_;
  ProjectorFn projector_;
  WorkerConfig config_;
  std::atomic<bool> stopping_{false};
  std::mutex mu_;
  std::condition_variable cv_;
  std::thread thread_;
};

}  // namespace hdmap::workers
