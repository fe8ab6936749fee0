// UploadDriveLog: the bidirectional upload stream, and the upload bookkeeping of ServiceContext
// (slots, validation checkpoints, the committed-upload -> job step, expiry).
//
// Protocol (docs/api.md "Uploads"): begin -> {chunk}* -> commit, one response per message. A chunk
// is acknowledged with the durable offset only after LogStore::AppendChunk returned (data and
// directory fsync'd) and the bytes passed LogStreamValidator. Bytes before the acknowledged offset
// are retries: LogStore checks they equal what is stored. A dropped connection loses nothing
// acknowledged; the client resumes with begin{upload_id} and continues from the answered offset.
#include "convert.hpp"
#include "hdmap/digest/sha256.hpp"
#include "log_stream_validator.hpp"
#include "service.hpp"
#include "stream_reactor.hpp"

namespace hdmap::server {

using namespace hdmap::v1;

// ------------------------------------------------------------------ ServiceContext: uploads

std::shared_ptr<UploadSlot> ServiceContext::Slot(const std::string& upload_id) {
  std::lock_guard<std::mutex> lock(uploads_mu);
  auto& s = upload_slots[upload_id];
  if (!s) s = std::make_shared<UploadSlot>();
  return s;
}

void ServiceContext::DropSlot(const std::string& upload_id) {
  std::lock_guard<std::mutex> lock(uploads_mu);
  upload_slots.erase(upload_id);
}

std::string ServiceContext::FindJobOfLog(const storage::UploadRequest& r) const {
  storage::JobFilter f;
  f.map_id = r.map_id;
  f.kind = storage::JobKind::kDriveLog;
  f.log_id = r.log_id;
  f.limit = 1;
  auto jobs = stores->jobs->List(f);
  if (!jobs.ok() || jobs->empty()) return {};
  return jobs->front().job_id;
}

Result<std::string> ServiceContext::EnsureJob(const std::string& upload_id) {
  std::lock_guard<std::mutex> lock(enqueue_mu);
  HDMAP_ASSIGN_OR_RETURN(storage::UploadInfo u, stores->logs->GetUpload(upload_id));
  if (u.state != storage::UploadState::kCommitted) {
    return Status::FailedPrecondition("upload " + upload_id + " is not committed");
  }
  if (!u.job_id.empty()) return u.job_id;
  // A crash between Enqueue and SetUploadJob leaves a job that is not recorded: reuse it.
  std::string job_id = FindJobOfLog(u.request);
  if (job_id.empty()) {
    HDMAP_ASSIGN_OR_RETURN(storage::Job job,
                           stores->jobs->Enqueue(u.request.map_id, u.request.log_id, u.request.vehicle_id));
    job_id = job.job_id;
    log->info("event=job_enqueued job_id={} upload_id={} log_id={} map_id={} vehicle_id={}", job_id, upload_id,
              u.request.log_id, u.request.map_id, u.request.vehicle_id);
  }
  HDMAP_RETURN_IF_ERROR(stores->logs->SetUploadJob(upload_id, job_id));
  return job_id;
}

bool ServiceContext::LookAgain(std::function<void()> fn) {
  auto look = std::make_shared<PendingLook>();
  look->fn = std::move(fn);
  {
    std::lock_guard<std::mutex> lock(looks_mu);
    std::erase_if(looks, [](const auto& l) { return l->ran.load(); });
    looks.push_back(look);
  }
  return executor->PostAfter(std::chrono::milliseconds(config.watch.poll_interval_ms), [look] { look->Run(); });
}

void ServiceContext::WakeWatchers() {
  std::vector<std::shared_ptr<PendingLook>> due;
  {
    std::lock_guard<std::mutex> lock(looks_mu);
    due.swap(looks);
  }
  for (auto& look : due) {
    if (!look->ran.load()) (void)executor->Post([look] { look->Run(); });
  }
}

void ServiceContext::SweepBlobs(bool force) {
  if (!stores || config.storage.orphan_blob_grace_s == 0) return;
  const int64_t now = NowNs();
  if (!force && now - last_blob_sweep_ns.load() < config.storage.blob_sweep_interval_s * 1000000000LL) return;
  last_blob_sweep_ns.store(now);
  auto r = stores->tiles->SweepOrphanBlobs(config.storage.orphan_blob_grace_s * 1000000000LL, false);
  if (!r.ok()) {
    log->error("event=blob_sweep_failed error=\"{}\"", r.status().ToString());
    return;
  }
  log->info("event=blob_sweep examined={} orphans={} deleted={} bytes_deleted={}", r->examined, r->orphans, r->deleted,
            r->bytes_deleted);
}

void ServiceContext::SweepUploads() {
  if (!stores) return;
  const int64_t cutoff = NowNs() - config.uploads.expire_after_s * 1000000000LL;
  auto n = stores->logs->ExpireUploads(cutoff);
  if (!n.ok()) {
    log->error("event=upload_expiry_failed error=\"{}\"", n.status().ToString());
    return;
  }
  std::vector<std::string> ids;
  {
    std::lock_guard<std::mutex> lock(uploads_mu);
    for (const auto& [id, slot] : upload_slots) ids.push_back(id);
  }
  size_t dropped = 0;
  for (const auto& id : ids) {
    auto u = stores->logs->GetUpload(id);
    if ((!u.ok() && u.status().code() == StatusCode::kNotFound) ||
        (u.ok() && u->state != storage::UploadState::kOpen)) {
      DropSlot(id);
      ++dropped;
    }
  }
  if (*n > 0 || dropped > 0) log->info("event=uploads_expired expired={} slots_dropped={}", *n, dropped);
}

// --------------------------------------------------------------------------- the reactor

namespace {

class UploadReactor final
    : public StreamReactor<grpc::ServerBidiReactor<UploadDriveLogRequest, UploadDriveLogResponse>>,
      public StoppableStream {
 public:
  UploadReactor(ServiceContext* c, grpc::CallbackServerContext* ctx) : StreamReactor(c, ctx, "UploadDriveLog") {
    if (!Admit(ctx, Rpc::kUploadDriveLog) || !RegisterForShutdown(this)) return;
    ReadNext(&req_);
  }

  void OnReadDone(bool ok) override {
    if (!ReadDone()) return;
    if (!ok) {
      // The client closed its side (or went away): the upload stays open and resumable.
      End(Status::Ok());
      return;
    }
    Post([this] { Process(); });
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      End(Status::Cancelled("the client went away"));
    } else if (done_) {
      End(Status::Ok());
    } else if (c_->stopping.load()) {
      End(ShuttingDown());
    } else {
      ReadNext(&req_);
    }
  }

  void StopNow() override {
    StopIfReading([this] { return ShuttingDown(); });
  }

  void OnDone() override {
    UnregisterForShutdown(this);
    // Saving the checkpoint writes to the store: do it on the pool, not on a gRPC thread.
    if (!c_->executor->Post([this] {
          Detach();
          delete this;
        })) {
      Detach();
      delete this;
    }
  }

 private:
  Status ShuttingDown() const {
    return Status::Unavailable("server shutting down; resume the upload from offset " +
                               std::to_string(v_ ? v_->offset() : 0));
  }

  // FinishOnce with the upload's place in the access log.
  void End(const Status& s) {
    if (v_) call_.detail = "upload_id=" + info_.upload_id + " offset=" + std::to_string(v_->offset());
    FinishOnce(s);
  }

  void Process() {
    resp_.Clear();
    Status s = Handle();
    if (!s.ok()) {
      End(s);
      return;
    }
    WriteNext(&resp_);
  }

  Status Handle() {
    switch (req_.msg_case()) {
      case UploadDriveLogRequest::kBegin:
        return Begin(req_.begin());
      case UploadDriveLogRequest::kChunk:
        return Chunk(req_.chunk());
      case UploadDriveLogRequest::kCommit:
        return Commit();
      default:
        return Status::InvalidArgument("empty UploadDriveLogRequest: set begin, chunk or commit");
    }
  }

  Status Begin(const UploadBegin& b) {
    if (begun_) return Status::InvalidArgument("begin: only the first message of a stream may be begin");
    begun_ = true;
    auto& logs = *c_->stores->logs;
    const bool vehicle = principal_.role == Role::kVehicle;
    if (b.upload_id().empty()) {
      HDMAP_RETURN_IF_ERROR(ValidateId(b.log_id(), "begin.log_id"));
      HDMAP_RETURN_IF_ERROR(ValidateId(b.vehicle_id(), "begin.vehicle_id"));
      HDMAP_RETURN_IF_ERROR(c_->GetMap(b.map_id(), "begin.map_id").status());
      const uint64_t kMinLog = 3 * 16 + storage_min_payload_;
      if (b.size_bytes() < kMinLog) {
        return Status::InvalidArgument("begin.size_bytes is " + std::to_string(b.size_bytes()) +
                                       " (a drive log has at least " + std::to_string(kMinLog) + " bytes)");
      }
      if (b.size_bytes() > c_->config.limits.max_upload_bytes) {
        return Status::InvalidArgument("begin.size_bytes " + std::to_string(b.size_bytes()) +
                                       " exceeds limits.max_upload_bytes " +
                                       std::to_string(c_->config.limits.max_upload_bytes));
      }
      if (!digest::IsLowerSha256Hex(b.sha256_hex())) {
        return Status::InvalidArgument("begin.sha256_hex must be 64 lowercase hex digits (SHA-256 of the file)");
      }
      if (vehicle && b.vehicle_id() != principal_.vehicle_id) {
        return Status(StatusCode::kPermissionDenied, "begin.vehicle_id '" + b.vehicle_id() +
                                                         "': this vehicle token may only upload logs of '" +
                                                         principal_.vehicle_id + "'");
      }
      storage::UploadRequest r;
      r.log_id = b.log_id();
      r.vehicle_id = b.vehicle_id();
      r.map_id = b.map_id();
      r.size_bytes = b.size_bytes();
      r.sha256_hex = b.sha256_hex();
      auto info = logs.BeginUpload(r);
      if (!info.ok() && info.status().code() == StatusCode::kAlreadyExists) {
        // The same log (log id + hash) was committed before: never processed twice.
        resp_.set_duplicate(true);
        resp_.set_state(UPLOAD_COMMITTED);
        resp_.set_durable_offset(r.size_bytes);
        resp_.set_job_id(c_->FindJobOfLog(r));
        call_.detail = "log_id=" + r.log_id + " duplicate=true job_id=" + resp_.job_id();
        done_ = true;
        return Status::Ok();
      }
      HDMAP_RETURN_IF_ERROR(info.status());
      info_ = *info;
    } else {
      HDMAP_RETURN_IF_ERROR(ValidateId(b.upload_id(), "begin.upload_id"));
      HDMAP_ASSIGN_OR_RETURN(info_, logs.GetUpload(b.upload_id()));
      if (vehicle && info_.request.vehicle_id != principal_.vehicle_id) {
        return Status(StatusCode::kPermissionDenied, "upload " + b.upload_id() + " belongs to another vehicle");
      }
      c_->metrics.AddUploadResume();
      auto differs = [](const std::string& field) {
        return Status::InvalidArgument("begin." + field + " differs from the upload being resumed");
      };
      if (!b.log_id().empty() && b.log_id() != info_.request.log_id) return differs("log_id");
      if (!b.vehicle_id().empty() && b.vehicle_id() != info_.request.vehicle_id) return differs("vehicle_id");
      if (!b.map_id().empty() && b.map_id() != info_.request.map_id) return differs("map_id");
      if (b.size_bytes() != 0 && b.size_bytes() != info_.request.size_bytes) return differs("size_bytes");
      if (!b.sha256_hex().empty() && b.sha256_hex() != info_.request.sha256_hex) return differs("sha256_hex");
    }
    resp_.set_upload_id(info_.upload_id);
    switch (info_.state) {
      case storage::UploadState::kCommitted: {
        HDMAP_ASSIGN_OR_RETURN(std::string job, c_->EnsureJob(info_.upload_id));
        resp_.set_state(UPLOAD_COMMITTED);
        resp_.set_durable_offset(info_.request.size_bytes);
        resp_.set_job_id(job);
        done_ = true;
        return Status::Ok();
      }
      case storage::UploadState::kExpired:
        return Status::FailedPrecondition("upload " + info_.upload_id +
                                          " expired (untouched for uploads.expire_after_s); start a new upload");
      case storage::UploadState::kOpen:
        break;
    }
    Attach();
    resp_.set_state(UPLOAD_OPEN);
    resp_.set_durable_offset(v_->offset());
    call_.detail = "upload_id=" + info_.upload_id + " log_id=" + info_.request.log_id;
    return Status::Ok();
  }

  // Becomes the owner of the upload's slot and restores the validator at the last checkpoint.
  void Attach() {
    slot_ = c_->Slot(info_.upload_id);
    std::lock_guard<std::mutex> lock(slot_->mu);
    gen_ = ++slot_->gen;
    ExpectedLog e;
    e.log_id = info_.request.log_id;
    e.vehicle_id = info_.request.vehicle_id;
    e.map_id = info_.request.map_id;
    e.size_bytes = info_.request.size_bytes;
    if (principal_.role == Role::kVehicle) e.caller_vehicle_id = principal_.vehicle_id;
    v_ = std::make_unique<LogStreamValidator>(c_->frame_limits, c_->config.limits.max_frame_bytes, e);
    std::string ckpt = slot_->checkpoint;
    if (ckpt.empty()) {  // a restarted server: the last checkpoint the store holds
      auto saved = c_->stores->logs->LoadUploadCheckpoint(info_.upload_id);
      if (saved.ok()) {
        ckpt = std::move(saved->state);
      } else {
        c_->log->warn("event=upload_checkpoint_unreadable upload_id={} error=\"{}\"", info_.upload_id,
                      saved.status().message());
      }
    }
    if (!ckpt.empty()) {
      Status s = v_->Restore(ckpt);
      if (!s.ok() || v_->boundary() > info_.durable_offset) {
        c_->log->warn("event=upload_checkpoint_ignored upload_id={} reason=\"{}\"", info_.upload_id,
                      s.ok() ? "beyond the durable offset" : s.message());
        v_ = std::make_unique<LogStreamValidator>(c_->frame_limits, c_->config.limits.max_frame_bytes, e);
      }
    }
    slot_->checkpoint = v_->Checkpoint();
    slot_->checkpoint_boundary = v_->boundary();
    store_durable_ = info_.durable_offset;
  }

  Status Owned() const {
    if (slot_->gen != gen_)
      return Status(StatusCode::kAborted, "upload " + info_.upload_id + " was resumed by a newer stream");
    return Status::Ok();
  }

  Status Chunk(const UploadChunk& ch) {
    if (!v_) return Status::FailedPrecondition("chunk before begin (or after the upload was committed)");
    const std::string& data = ch.data();
    if (data.empty()) return Status::InvalidArgument("chunk.data is empty");
    if (data.size() > c_->config.limits.max_chunk_bytes) {
      return Status::InvalidArgument("chunk.data has " + std::to_string(data.size()) +
                                     " bytes (limits.max_chunk_bytes " +
                                     std::to_string(c_->config.limits.max_chunk_bytes) + ")");
    }
    std::lock_guard<std::mutex> lock(slot_->mu);
    HDMAP_RETURN_IF_ERROR(Owned());
    auto& logs = *c_->stores->logs;
    const uint64_t off = ch.offset();
    const uint64_t v = v_->offset();
    if (off > v) {
      return Status::FailedPrecondition("chunk.offset " + std::to_string(off) + " is beyond the durable offset " +
                                        std::to_string(v) + ": resume from " + std::to_string(v));
    }
    const uint64_t end = off + data.size();
    if (off < v) {  // a retry: the store checks the bytes equal what it holds
      const uint64_t n = std::min(end, v) - off;
      HDMAP_RETURN_IF_ERROR(logs.AppendChunk(info_.upload_id, off, std::string_view(data).substr(0, n)).status());
    }
    if (end > v) {
      const std::string_view fresh = std::string_view(data).substr(v - off);
      HDMAP_RETURN_IF_ERROR(v_->Feed(fresh));
      uint64_t pos = v;
      std::string_view rest = fresh;
      Status st;
      while (!rest.empty()) {
        // Bytes the store already holds (after a restart the validator resumes at an earlier
        // checkpoint) are appended separately so each call is either a retry or new bytes.
        const uint64_t n = pos < store_durable_ ? std::min<uint64_t>(rest.size(), store_durable_ - pos) : rest.size();
        auto r = logs.AppendChunk(info_.upload_id, pos, rest.substr(0, n));
        if (!r.ok()) {
          st = r.status();
          break;
        }
        store_durable_ = std::max(store_durable_, *r);
        pos += n;
        rest.remove_prefix(n);
      }
      if (!st.ok()) {
        v_->Rollback();
        return st;
      }
      v_->Commit();
      c_->metrics.AddUploadBytes(fresh.size());
      if (v_->boundary() != slot_->checkpoint_boundary) {
        slot_->checkpoint = v_->Checkpoint();
        slot_->checkpoint_boundary = v_->boundary();
        if (slot_->checkpoint_boundary - slot_->persisted_boundary >= c_->config.uploads.checkpoint_interval_bytes) {
          Status ps = SaveCheckpoint();
          if (ps.ok()) {
            slot_->persisted_boundary = slot_->checkpoint_boundary;
          } else {
            c_->log->warn("event=upload_checkpoint_failed upload_id={} error=\"{}\"", info_.upload_id, ps.message());
          }
        }
      }
    }
    resp_.set_upload_id(info_.upload_id);
    resp_.set_state(UPLOAD_OPEN);
    resp_.set_durable_offset(v_->offset());
    return Status::Ok();
  }

  Status Commit() {
    if (!v_) return Status::FailedPrecondition("commit before begin (or after the upload was committed)");
    {
      std::lock_guard<std::mutex> lock(slot_->mu);
      HDMAP_RETURN_IF_ERROR(Owned());
      if (v_->offset() != info_.request.size_bytes) {
        return Status::FailedPrecondition("upload incomplete: " + std::to_string(v_->offset()) + " of " +
                                          std::to_string(info_.request.size_bytes) + " bytes received; resume from " +
                                          std::to_string(v_->offset()));
      }
      if (!v_->complete()) {
        return Status::InvalidArgument("the drive log ends without its end-of-log chunk (a truncated file?)");
      }
      HDMAP_RETURN_IF_ERROR(c_->stores->logs->CommitUpload(info_.upload_id).status());
    }
    HDMAP_ASSIGN_OR_RETURN(std::string job, c_->EnsureJob(info_.upload_id));
    c_->DropSlot(info_.upload_id);
    resp_.set_upload_id(info_.upload_id);
    resp_.set_state(UPLOAD_COMMITTED);
    resp_.set_durable_offset(info_.request.size_bytes);
    resp_.set_job_id(job);
    call_.detail = "upload_id=" + info_.upload_id + " log_id=" + info_.request.log_id + " job_id=" + job +
                   " frames=" + std::to_string(v_->frames()) + " bytes=" + std::to_string(info_.request.size_bytes);
    committed_ = true;
    done_ = true;
    return Status::Ok();
  }

  // Writes the last checkpoint of an upload this stream still owns (the stream ended).
  void Detach() {
    if (!slot_ || committed_) return;
    std::lock_guard<std::mutex> lock(slot_->mu);
    if (slot_->gen != gen_ || slot_->checkpoint_boundary <= slot_->persisted_boundary) return;
    if (SaveCheckpoint().ok()) {
      slot_->persisted_boundary = slot_->checkpoint_boundary;
    }
  }

  // Saves the slot's checkpoint in the store (caller holds slot_->mu).
  Status SaveCheckpoint() {
    storage::UploadCheckpoint ckpt;
    ckpt.offset = slot_->checkpoint_boundary;
    ckpt.state = slot_->checkpoint;
    return c_->stores->logs->SaveUploadCheckpoint(info_.upload_id, ckpt).WithContext("upload checkpoint");
  }

  static constexpr uint64_t storage_min_payload_ = 8;  // the end chunk's frame count

  // Touched by one thread at a time (one operation in flight).
  UploadDriveLogRequest req_;
  UploadDriveLogResponse resp_;
  bool begun_ = false, done_ = false, committed_ = false;
  storage::UploadInfo info_;
  std::shared_ptr<UploadSlot> slot_;
  uint64_t gen_ = 0;
  std::unique_ptr<LogStreamValidator> v_;
  uint64_t store_durable_ = 0;
};

}  // namespace

grpc::ServerBidiReactor<UploadDriveLogRequest, UploadDriveLogResponse>* NewUploadReactor(
    ServiceContext* ctx, grpc::CallbackServerContext* call) {
  return new UploadReactor(ctx, call);
}

}  // namespace hdmap::server
