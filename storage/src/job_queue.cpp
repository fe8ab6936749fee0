// SqliteJobQueue: a persistent job queue with leases. Every state change is one BEGIN IMMEDIATE
// transaction, so two workers (threads or processes) can never lease the same job at once.
#include <cmath>
#include <limits>

#include "engine.hpp"
#include "store_factories.hpp"

namespace hdmap::storage {
namespace {

constexpr int64_t kMaxLeaseMs = 24LL * 3600 * 1000;
constexpr size_t kMaxResultBytes = 64u << 20;
constexpr size_t kMaxErrorBytes = 64u << 10;

constexpr const char* kJobSelect =
    "SELECT job_id, map_id, log_id, vehicle_id, state, attempts, lease_owner, lease_expiry_ns, stage, frames_done, "
    "frames_total, eta_s, result, error, cancel_requested, created_ns, updated_ns, kind, target_id FROM jobs ";

Job ReadJobRow(const sql::Stmt& s) {
  Job j;
  j.job_id = s.Text(0);
  j.map_id = s.Text(1);
  j.log_id = s.Text(2);
  j.vehicle_id = s.Text(3);
  j.state = static_cast<JobState>(s.Int(4));
  j.attempts = static_cast<uint32_t>(s.UInt(5));
  j.lease_owner = s.Text(6);
  j.lease_expiry_ns = s.Int(7);
  j.progress.stage = s.Text(8);
  j.progress.frames_done = s.UInt(9);
  j.progress.frames_total = s.UInt(10);
  j.progress.eta_s = s.Double(11);
  j.result = s.Blob(12);
  j.error = s.Text(13);
  j.cancel_requested = s.Int(14) != 0;
  j.created_ns = s.Int(15);
  j.updated_ns = s.Int(16);
  j.kind = static_cast<JobKind>(s.Int(17));
  j.target_id = s.Text(18);
  return j;
}

Result<Job> LoadJob(sql::Connection& c, const std::string& job_id) {
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kJobSelect) + "WHERE job_id = ?1"));
  HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, job_id).Step());
  if (!row) return Status::NotFound("job '" + job_id + "' not found");
  return ReadJobRow(s);
}

const char* StateName(JobState s) {
  switch (s) {
    case JobState::kQueued:
      return "queued";
    case JobState::kRunning:
      return "running";
    case JobState::kSucceeded:
      return "succeeded";
    case JobState::kFailed:
      return "failed";
    case JobState::kCancelled:
      return "cancelled";
  }
  return "unknown";
}

Status ValidateSpec(const JobSpec& spec) {
  HDMAP_RETURN_IF_ERROR(ValidateMapId(spec.map_id));
  switch (spec.kind) {
    case JobKind::kDriveLog:
      HDMAP_RETURN_IF_ERROR(ValidateId("log_id", spec.log_id));
      HDMAP_RETURN_IF_ERROR(ValidateId("vehicle_id", spec.vehicle_id));
      if (!spec.target_id.empty()) return Status::InvalidArgument("target_id: a drive-log job takes none");
      return Status::Ok();
    case JobKind::kReviewApply:
    case JobKind::kRevert:
      HDMAP_RETURN_IF_ERROR(ValidateId("target_id", spec.target_id));
      if (!spec.log_id.empty() || !spec.vehicle_id.empty()) {
        return Status::InvalidArgument(std::string("log_id, vehicle_id: a ") + JobKindName(spec.kind) +
                                       " job takes none");
      }
      return Status::Ok();
  }
  return Status::InvalidArgument("kind: unknown job kind " + std::to_string(static_cast<int>(spec.kind)));
}

Status ValidateLease(int64_t lease_ms) {
  if (lease_ms <= 0 || lease_ms > kMaxLeaseMs) return Status::InvalidArgument("lease_ms: must be in (0, 24 h]");
  return Status::Ok();
}

// The lease checks shared by Heartbeat and Finish.
Status CheckLease(const Job& j, const std::string& worker_id, int64_t now) {
  if (j.state != JobState::kRunning) {
    return AbortedError("job '" + j.job_id + "' lease lost: the job is " + StateName(j.state));
  }
  if (j.lease_owner != worker_id) {
    return AbortedError("job '" + j.job_id + "' lease lost: now held by '" + j.lease_owner + "'");
  }
  if (j.lease_expiry_ns < now) {
    return AbortedError("job '" + j.job_id + "' lease lost: expired " +
                        std::to_string((now - j.lease_expiry_ns) / 1000000) + " ms ago");
  }
  return Status::Ok();
}

class SqliteJobQueue final : public JobQueue {
 public:
  explicit SqliteJobQueue(std::shared_ptr<Engine> e) : e_(std::move(e)) {}

  using JobQueue::Enqueue;
  Result<Job> Enqueue(const JobSpec& spec) override {
    HDMAP_RETURN_IF_ERROR(ValidateSpec(spec));
    const std::string& map_id = spec.map_id;
    const int64_t now = e_->Now();
    const std::string new_id = e_->NewId("job-");
    Job out;
    HDMAP_RETURN_IF_ERROR(e_->WriteAnnounced([&](sql::Connection& c) -> Status {
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM maps WHERE map_id = ?1"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map_id).Step());
        if (!row) return Status::NotFound("map '" + map_id + "' not found");
      }
      {
        HDMAP_ASSIGN_OR_RETURN(
            sql::Stmt s, c.Prepare(std::string(kJobSelect) + "WHERE map_id = ?1 AND kind = ?2 AND log_id = ?3 AND "
                                                             "target_id = ?4"));
        HDMAP_ASSIGN_OR_RETURN(
            bool row,
            s.Bind(1, map_id).Bind(2, static_cast<int>(spec.kind)).Bind(3, spec.log_id).Bind(4, spec.target_id).Step());
        if (row) {
          out = ReadJobRow(s);
          return Status::Ok();
        }
      }
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                               c.Prepare("INSERT INTO jobs(job_id, map_id, log_id, vehicle_id, state, created_ns, "
                                         "updated_ns, kind, target_id) VALUES (?1, ?2, ?3, ?4, 0, ?5, ?5, ?6, ?7)"));
        HDMAP_RETURN_IF_ERROR(s.Bind(1, new_id)
                                  .Bind(2, map_id)
                                  .Bind(3, spec.log_id)
                                  .Bind(4, spec.vehicle_id)
                                  .Bind(5, now)
                                  .Bind(6, static_cast<int>(spec.kind))
                                  .Bind(7, spec.target_id)
                                  .Run());
      }
      HDMAP_ASSIGN_OR_RETURN(out, LoadJob(c, new_id));
      return Status::Ok();
    }));
    return out;
  }

  Result<std::optional<Job>> Lease(const std::string& worker_id, int64_t lease_ms) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("worker_id", worker_id));
    HDMAP_RETURN_IF_ERROR(ValidateLease(lease_ms));
    const int64_t now = e_->Now();
    const int64_t max_attempts = e_->config().max_job_attempts;
    std::optional<Job> out;
    // Row-locked: on PostgreSQL each worker takes the oldest job no other worker has locked
    // (SKIP LOCKED) instead of every worker conflicting on the same one and retrying.
    HDMAP_RETURN_IF_ERROR(e_->WriteAnnounced(
        [&](sql::Connection& c) -> Status {
          out.reset();  // a transaction run again must not return the rolled-back attempt's job
          // Expired leases first: a cancel request ends the job; too many attempts fail it.
          {
            HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("UPDATE jobs SET state = 4, updated_ns = ?1 WHERE state = 1 "
                                                          "AND lease_expiry_ns < ?1 AND cancel_requested = 1"));
            HDMAP_RETURN_IF_ERROR(s.Bind(1, now).Run());
          }
          {
            HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                                   c.Prepare("UPDATE jobs SET state = 3, updated_ns = ?1, error = 'lease expired ' || "
                                             "attempts || ' times (the worker stopped heart-beating each time)' "
                                             "WHERE state = 1 AND lease_expiry_ns < ?1 AND attempts >= ?2"));
            HDMAP_RETURN_IF_ERROR(s.Bind(1, now).Bind(2, max_attempts).Run());
          }
          std::string job_id;
          {
            HDMAP_ASSIGN_OR_RETURN(
                sql::Stmt s, c.Prepare(std::string("SELECT job_id FROM jobs WHERE state = 0 OR (state = 1 AND "
                                                   "lease_expiry_ns < ?1) ORDER BY created_ns, rowid LIMIT 1") +
                                       (c.dialect() == sql::Dialect::kPostgres ? " FOR UPDATE SKIP LOCKED" : "")));
            HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, now).Step());
            if (!row) return Status::Ok();
            job_id = s.Text(0);
          }
          {
            HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                                   c.Prepare("UPDATE jobs SET state = 1, lease_owner = ?2, lease_expiry_ns = ?3, "
                                             "attempts = attempts + 1, updated_ns = ?4 WHERE job_id = ?1"));
            HDMAP_RETURN_IF_ERROR(
                s.Bind(1, job_id).Bind(2, worker_id).Bind(3, now + lease_ms * 1000000).Bind(4, now).Run());
          }
          HDMAP_ASSIGN_OR_RETURN(Job j, LoadJob(c, job_id));
          out = std::move(j);
          return Status::Ok();
        },
        /*row_locked=*/true));
    return out;
  }

  Status Heartbeat(const std::string& job_id, const std::string& worker_id, int64_t lease_ms,
                   const JobProgress& progress) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("worker_id", worker_id));
    HDMAP_RETURN_IF_ERROR(ValidateLease(lease_ms));
    if (progress.stage.size() > 64) return Status::InvalidArgument("progress.stage: longer than 64 characters");
    if (!std::isfinite(progress.eta_s) || progress.eta_s < 0) {
      return Status::InvalidArgument("progress.eta_s: must be finite and >= 0");
    }
    if (progress.frames_done > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()) ||
        progress.frames_total > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
      return Status::InvalidArgument("progress.frames_done/frames_total: out of range");
    }
    const int64_t now = e_->Now();
    bool cancel = false;
    HDMAP_RETURN_IF_ERROR(e_->WriteAnnounced([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(Job j, LoadJob(c, job_id));
      HDMAP_RETURN_IF_ERROR(CheckLease(j, worker_id, now));
      cancel = j.cancel_requested;
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("UPDATE jobs SET lease_expiry_ns = ?2, stage = ?3, frames_done = ?4, "
                                       "frames_total = ?5, eta_s = ?6, updated_ns = ?7 WHERE job_id = ?1"));
      return s.Bind(1, job_id)
          .Bind(2, now + lease_ms * 1000000)
          .Bind(3, progress.stage)
          .Bind(4, progress.frames_done)
          .Bind(5, progress.frames_total)
          .Bind(6, progress.eta_s)
          .Bind(7, now)
          .Run();
    }));
    if (cancel) return Status::Cancelled("job '" + job_id + "': cancel requested");
    return Status::Ok();
  }

  Status Finish(const std::string& job_id, const std::string& worker_id, JobState final_state,
                const std::string& result, const std::string& error) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("worker_id", worker_id));
    if (final_state != JobState::kSucceeded && final_state != JobState::kFailed &&
        final_state != JobState::kCancelled) {
      return Status::InvalidArgument("final_state: must be succeeded, failed or cancelled");
    }
    if (result.size() > kMaxResultBytes) return Status::InvalidArgument("result: larger than 64 MiB");
    if (error.size() > kMaxErrorBytes) return Status::InvalidArgument("error: larger than 64 KiB");
    const int64_t now = e_->Now();
    return e_->WriteAnnounced([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(Job j, LoadJob(c, job_id));
      HDMAP_RETURN_IF_ERROR(CheckLease(j, worker_id, now));
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("UPDATE jobs SET state = ?2, result = ?3, error = ?4, "
                                                    "lease_expiry_ns = 0, updated_ns = ?5 WHERE job_id = ?1"));
      return s.Bind(1, job_id)
          .Bind(2, static_cast<int>(final_state))
          .BindBlob(3, result)
          .Bind(4, error)
          .Bind(5, now)
          .Run();
    });
  }

  Status Release(const std::string& job_id, const std::string& worker_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("worker_id", worker_id));
    const int64_t now = e_->Now();
    return e_->WriteAnnounced([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(Job j, LoadJob(c, job_id));
      HDMAP_RETURN_IF_ERROR(CheckLease(j, worker_id, now));
      HDMAP_ASSIGN_OR_RETURN(
          sql::Stmt s,
          c.Prepare(j.cancel_requested
                        ? "UPDATE jobs SET state = 4, lease_expiry_ns = 0, updated_ns = ?2 WHERE job_id = ?1"
                        : "UPDATE jobs SET state = 0, lease_owner = '', lease_expiry_ns = 0, attempts = "
                          "CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END, stage = '', frames_done = 0, "
                          "frames_total = 0, eta_s = 0, "
                          "updated_ns = ?2 WHERE job_id = ?1"));
      return s.Bind(1, job_id).Bind(2, now).Run();
    });
  }

  Status Cancel(const std::string& job_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    const int64_t now = e_->Now();
    return e_->WriteAnnounced([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(Job j, LoadJob(c, job_id));
      const char* sql = nullptr;
      switch (j.state) {
        case JobState::kQueued:
          sql = "UPDATE jobs SET state = 4, cancel_requested = 1, updated_ns = ?2 WHERE job_id = ?1";
          break;
        case JobState::kRunning:
          sql = "UPDATE jobs SET cancel_requested = 1, updated_ns = ?2 WHERE job_id = ?1";
          break;
        default:
          return Status::FailedPrecondition("job '" + job_id + "' already " + StateName(j.state));
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(sql));
      return s.Bind(1, job_id).Bind(2, now).Run();
    });
  }

  Result<Job> Get(const std::string& job_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("job_id", job_id));
    Job out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(out, LoadJob(c, job_id));
      return Status::Ok();
    }));
    return out;
  }

  Result<JobQueueStats> Stats() override {
    JobQueueStats out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT state, COUNT(*), MIN(created_ns) FROM jobs "
                                                    "WHERE state = ?1 OR state = ?2 GROUP BY state"));
      s.Bind(1, static_cast<int>(JobState::kQueued)).Bind(2, static_cast<int>(JobState::kRunning));
      while (true) {
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) break;
        if (s.Int(0) == static_cast<int>(JobState::kQueued)) {
          out.queued = static_cast<uint64_t>(s.Int(1));
          out.oldest_queued_created_ns = s.Int(2);
        } else {
          out.running = static_cast<uint64_t>(s.Int(1));
        }
      }
      return Status::Ok();
    }));
    return out;
  }

  Result<std::vector<Job>> List(const JobFilter& filter) override {
    if (filter.map_id) HDMAP_RETURN_IF_ERROR(ValidateMapId(*filter.map_id));
    if (filter.vehicle_id) HDMAP_RETURN_IF_ERROR(ValidateId("vehicle_id", *filter.vehicle_id));
    if (filter.log_id) HDMAP_RETURN_IF_ERROR(ValidateId("log_id", *filter.log_id));
    if (filter.state) {
      const int st = static_cast<int>(*filter.state);
      if (st < 0 || st > 4) return Status::InvalidArgument("state: unknown value " + std::to_string(st));
    }
    std::vector<Job> out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(
          sql::Stmt s,
          c.Prepare(std::string(kJobSelect) + "WHERE (map_id = ?1 OR ?1 IS NULL) AND (vehicle_id = ?2 OR ?2 IS NULL) "
                                              "AND (log_id = ?3 OR ?3 IS NULL) AND (state = ?4 OR ?4 IS NULL) "
                                              "AND (kind = ?6 OR ?6 IS NULL) "
                                              "AND (created_ns < ?7 OR ?7 IS NULL OR (created_ns = ?7 AND rowid < "
                                              "COALESCE((SELECT j.rowid FROM jobs j WHERE j.job_id = ?8), 0))) "
                                              "ORDER BY created_ns DESC, rowid DESC LIMIT ?5"));
      if (filter.map_id) s.Bind(1, *filter.map_id);
      if (filter.vehicle_id) s.Bind(2, *filter.vehicle_id);
      if (filter.log_id) s.Bind(3, *filter.log_id);
      if (filter.state) s.Bind(4, static_cast<int>(*filter.state));
      if (filter.kind) s.Bind(6, static_cast<int>(*filter.kind));
      if (filter.after) s.Bind(7, filter.after->first).Bind(8, filter.after->second);
      s.Bind(5, ClampLimit(filter.limit));
      while (true) {
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) break;
        out.push_back(ReadJobRow(s));
      }
      return Status::Ok();
    }));
    return out;
  }

 private:
  std::shared_ptr<Engine> e_;
};

}  // namespace

const char* JobKindName(JobKind k) {
  switch (k) {
    case JobKind::kDriveLog:
      return "drive_log";
    case JobKind::kReviewApply:
      return "review_apply";
    case JobKind::kRevert:
      return "revert";
  }
  return "unknown";
}

std::shared_ptr<JobQueue> NewSqliteJobQueue(std::shared_ptr<Engine> engine) {
  return std::make_shared<SqliteJobQueue>(std::move(engine));
}

}  // namespace hdmap::storage
