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

/// The map's geo-referencing from its stored settings (the server parses projector_yaml).
using ProjectorFn = std::function<Result<core::MapProjector>(const storage::MapInfo&)>;

struct WorkerConfig {
  std::string worker_id = "worker";  ///< lease owner name (unique per worker)
  int64_t lease_ms = 120'000;        ///< a lease lasts this long without a heartbeat
  int64_t heartbeat_ms = 2'000;      ///< heartbeats (and progress) at most this often
  int64_t idle_poll_ms = 200;        ///< when the queue is empty, look again after this
  PipelineConfig pipeline;
  /// Score the dynamic filter against the logs' truth labels (TruthLabelScorer) and add the
  /// figures to each drive-log job's summary: for simulator logs (the demo, evaluations).
  bool score_truth_labels = false;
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
  /// Stops the background thread after its current job step (a running job is abandoned at its
  /// next heartbeat; its lease expires and another worker takes it over). Idempotent.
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
