#include "hdmap/workers/worker.hpp"

#include <chrono>

#include "hdmap/storage/projector_yaml.hpp"
#include "hdmap/workers/truth_scorer.hpp"
#include "job_result_proto.hpp"

namespace hdmap::workers {
namespace {

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// A log value in double quotes, its quotes, backslashes and line breaks escaped.
std::string Quoted(const std::string& v) {
  std::string out = "\"";
  for (char c : v) {
    if (c == '"' || c == '\\') out += '\\';
    out += c == '\n' ? ' ' : c;
  }
  return out + "\"";
}

}  // namespace

ProjectorFn StoredProjector() {
  return [](const storage::MapInfo& m) -> Result<core::MapProjector> {
    HDMAP_ASSIGN_OR_RETURN(core::ProjectorInfo info, storage::ParseProjectorInfoYaml(m.projector_yaml));
    return core::MapProjector::Create(info);
  };
}

Worker::Worker(storage::Stores stores, ProjectorFn projector, WorkerConfig config)
    : stores_(std::move(stores)), projector_(std::move(projector)), config_(std::move(config)) {}

Worker::~Worker() { Stop(); }

Result<WorkerRun> Worker::RunOnce() {
  WorkerRun run;
  HDMAP_ASSIGN_OR_RETURN(std::optional<storage::Job> leased, stores_.jobs->Lease(config_.worker_id, config_.lease_ms));
  if (!leased) return run;
  const storage::Job job = *leased;
  run.leased = true;
  run.job_id = job.job_id;
  const int64_t t_start = NowMs();
  const std::string who = " job=" + job.job_id + " worker=" + config_.worker_id;
  auto log = [&](const std::string& line) {
    if (config_.log_line) config_.log_line(line);
  };
  log("event=job_leased" + who + " kind=" + storage::JobKindName(job.kind) + " map=" + job.map_id +
      " attempt=" + std::to_string(job.attempts));

  // A heartbeat (with the progress) at each stage change, else at most every heartbeat_ms.
  int64_t last_beat = 0, stage_start = t_start;
  std::string last_stage;
  auto stage_done = [&](int64_t now) {
    if (!last_stage.empty()) {
      log("event=stage_done" + who + " stage=" + last_stage + " ms=" + std::to_string(now - stage_start));
    }
    stage_start = now;
  };
  Status stop_reason = Status::Ok();
  ProgressFn progress = [&](const storage::JobProgress& p) -> Status {
    if (stopping_.load()) return Status(StatusCode::kAborted, "worker stopping");
    const int64_t now = NowMs();
    if (p.stage == last_stage && now - last_beat < config_.heartbeat_ms) return Status::Ok();
    if (p.stage != last_stage) stage_done(now);
    last_beat = now;
    last_stage = p.stage;
    Status s = stores_.jobs->Heartbeat(job.job_id, config_.worker_id, config_.lease_ms, p);
    if (!s.ok()) stop_reason = s;
    return s;
  };

  Result<PipelineOutput> out = Status::Internal("not run");
  auto map = stores_.tiles->GetMap(job.map_id);
  if (!map.ok()) {
    out = map.status().WithContext("map " + job.map_id);
  } else {
    auto projector = projector_(*map);
    if (!projector.ok()) {
      out = projector.status().WithContext("map " + job.map_id + " geo-referencing");
    } else {
      TruthLabelScorer scorer;
      PipelineInput in{stores_, *map, *projector, job.job_id, job.log_id};
      if (config_.score_truth_labels) in.observer = &scorer;
      switch (job.kind) {
        case storage::JobKind::kReviewApply:
          out = ApplyReviewedRegion(in, job.target_id, config_.pipeline, progress);
          break;
        case storage::JobKind::kRevert:
          out = RevertJob(in, job.target_id, config_.pipeline, progress);
          break;
        case storage::JobKind::kDriveLog:
          out = RunPipeline(in, config_.pipeline, progress);
          break;
      }
    }
  }
  const int64_t t_end = NowMs();
  const std::string took = " ms=" + std::to_string(t_end - t_start);
  if (out.ok()) {
    stage_done(t_end);
    std::string bytes;
    ToProto(out->result).SerializeToString(&bytes);
    HDMAP_RETURN_IF_ERROR(
        stores_.jobs->Finish(job.job_id, config_.worker_id, storage::JobState::kSucceeded, bytes, ""));
    run.final_state = storage::JobState::kSucceeded;
    log("event=job_succeeded" + who + took + " map_version=" + std::to_string(out->result.stats.map_version));
    return run;
  }
  const Status& err = out.status();
  run.error = err.ToString();
  if (err.code() == StatusCode::kAborted) {
    run.final_state = storage::JobState::kRunning;  // lease lost or stopping: someone else finishes it
    if (stopping_.load() && stop_reason.ok()) {
      // Draining: give the job back at once rather than let its lease run out.
      const Status released = stores_.jobs->Release(job.job_id, config_.worker_id);
      log(released.ok() ? "event=job_released" + who + took + " stage=" + last_stage
                        : "event=job_release_failed" + who + " reason=" + Quoted(released.message()));
    } else {
      log("event=job_lease_lost" + who + took + " reason=" + Quoted(err.message()));
    }
    return run;
  }
  if (err.code() == StatusCode::kCancelled) {
    HDMAP_RETURN_IF_ERROR(
        stores_.jobs->Finish(job.job_id, config_.worker_id, storage::JobState::kCancelled, "", "cancelled by request"));
    run.final_state = storage::JobState::kCancelled;
    log("event=job_cancelled" + who + took);
    return run;
  }
  HDMAP_RETURN_IF_ERROR(
      stores_.jobs->Finish(job.job_id, config_.worker_id, storage::JobState::kFailed, "", err.message()));
  run.final_state = storage::JobState::kFailed;
  log("event=job_failed" + who + took + " reason=" + Quoted(err.message()));
  return run;
}

void Worker::Start() {
  if (thread_.joinable()) return;
  stopping_ = false;
  thread_ = std::thread([this] { Loop(); });
}

void Worker::Stop() {
  stopping_ = true;
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void Worker::Loop() {
  while (!stopping_.load()) {
    auto r = RunOnce();
    if (r.ok() && r->leased) continue;
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait_for(lock, std::chrono::milliseconds(config_.idle_poll_ms), [this] { return stopping_.load(); });
  }
}

}  // namespace hdmap::workers
