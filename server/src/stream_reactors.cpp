// The streaming RPCs other than UploadDriveLog: ImportBaseMap (client stream), WatchJob,
// FetchUpdatedTiles and WatchTiles (server streams). Each keeps one operation in flight; blocking
// storage and codec work runs on the executor; polls are delayed executor tasks.
#include <algorithm>
#include <map>

#include "convert.hpp"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/storage/tile_write.hpp"
#include "service.hpp"
#include "stream_reactor.hpp"

namespace hdmap::server {

using namespace hdmap::v1;

namespace {

// ------------------------------------------------------------------------- ImportBaseMap

class ImportReactor final : public StreamReactor<grpc::ServerReadReactor<ImportBaseMapRequest>>,
                            public StoppableStream {
 public:
  ImportReactor(ServiceContext* c, grpc::CallbackServerContext* ctx, ImportBaseMapResponse* resp)
      : StreamReactor(c, ctx, "ImportBaseMap"), ctx_(ctx), resp_(resp) {
    if (!Admit(ctx, Rpc::kImportBaseMap) || !RegisterForShutdown(this)) return;
    ReadNext(&req_);
  }

  void OnReadDone(bool ok) override {
    if (!ReadDone()) return;
    if (ok) {
      Post([this] { Process(); });
    } else {
      Post([this] { CommitAll(); });
    }
  }

  void StopNow() override {
    StopIfReading([] { return Status::Unavailable("server shutting down; nothing of this import was applied"); });
  }

  void OnDone() override {
    UnregisterForShutdown(this);
    delete this;
  }

 private:
  void Process() {
    Status s = Handle();
    if (!s.ok()) {
      FinishOnce(s);
      return;
    }
    if (Interrupted()) return;
    ReadNext(&req_);
  }

  Status Handle() {
    if (req_.has_begin()) {
      if (begun_) return Status::InvalidArgument("begin: only the first message may be begin");
      begun_ = true;
      const auto& b = req_.begin();
      HDMAP_ASSIGN_OR_RETURN(ms_, c_->GetMapStatic(b.map_id(), "begin.map_id"));
      HDMAP_RETURN_IF_ERROR(ValidateName(b.import_id(), "begin.import_id"));
      map_id_ = b.map_id();
      job_id_ = "import-" + b.import_id();
      replace_ = b.replace();
      call_.detail = "map_id=" + map_id_ + " import_id=" + b.import_id();
      return Status::Ok();
    }
    if (!req_.has_tile()) return Status::InvalidArgument("empty ImportBaseMapRequest: set begin or tile");
    if (!begun_) return Status::InvalidArgument("the first message must be begin");
    const auto& t = req_.tile();
    const std::string f = "tile[" + std::to_string(tiles_.size()) + "]";
    HDMAP_RETURN_IF_ERROR(ValidateTileKey(t.key(), f + ".key"));
    const core::TileKey key = FromProto(t.key());
    if (!keys_.insert(key).second) {
      return Status::InvalidArgument(f + ".key (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) +
                                     ") appears twice in the import");
    }
    if (t.exact_blob().empty()) return Status::InvalidArgument(f + ".exact_blob is empty");
    codec::DecodeOptions dopt;
    dopt.max_bytes = c_->config.limits.max_message_bytes;
    auto decoded = codec::DecodeTile(t.exact_blob(), dopt);
    if (!decoded.ok()) return Status::InvalidArgument(f + ".exact_blob: " + decoded.status().message());
    if (decoded->header.profile != codec::Profile::kExact) {
      return Status::InvalidArgument(f + ".exact_blob is a compact-profile tile; import the exact profile");
    }
    if (decoded->header.key != key) {
      return Status::InvalidArgument(f + ".exact_blob holds tile (" + std::to_string(decoded->header.key.ix) + ", " +
                                     std::to_string(decoded->header.key.iy) + "), not the key given");
    }
    const core::TileConfig& tc = decoded->tile.config();
    if (tc.tile_size != ms_.tile_config.tile_size || tc.ndt_resolutions != ms_.tile_config.ndt_resolutions ||
        tc.evidence_resolution != ms_.tile_config.evidence_resolution) {
      return Status::InvalidArgument(f + ".exact_blob: its tile layout (size " + std::to_string(tc.tile_size) +
                                     " m) differs from the map's tile_layout");
    }
    // Re-encoded under this map's id (tiles may have been built before the map was named).
    HDMAP_ASSIGN_OR_RETURN(storage::TileWrite w, storage::EncodeTileWrite(decoded->tile, map_id_));
    w.key = key;
    bytes_ += w.exact_blob.size() + w.compact_blob.size();
    if (bytes_ > c_->config.limits.max_import_bytes) {
      return Status::ResourceExhausted("the import exceeds limits.max_import_bytes (" +
                                       std::to_string(c_->config.limits.max_import_bytes) + ")");
    }
    tiles_.push_back(std::move(w));
    return Status::Ok();
  }

  void CommitAll() {
    // A client that cancels also ends the read stream: never commit a partial import.
    if (cancelled_.load() || ctx_->IsCancelled()) {
      FinishOnce(Status::Cancelled("the import was cancelled by the client; nothing was applied"));
      return;
    }
    if (!begun_) {
      FinishOnce(Status::InvalidArgument("the import sent no begin message"));
      return;
    }
    storage::JobCommit commit;
    commit.map_id = map_id_;
    commit.job_id = job_id_;
    uint32_t deleted = 0;
    if (replace_) {
      storage::TileQuery q;
      q.map_id = map_id_;
      auto current = c_->stores->tiles->ListTiles(q);
      if (!current.ok()) {
        FinishOnce(current.status());
        return;
      }
      for (const auto& t : *current) {
        if (t.deleted || keys_.count(t.key)) continue;
        storage::TileWrite d;
        d.key = t.key;
        d.deleted = true;
        tiles_.push_back(std::move(d));
        ++deleted;
      }
    }
    const uint32_t written = static_cast<uint32_t>(tiles_.size()) - deleted;
    commit.tiles = std::move(tiles_);
    auto v = c_->stores->tiles->CommitJob(commit);
    resp_->set_job_id(job_id_);
    if (!v.ok() && v.status().code() == StatusCode::kAlreadyExists) {
      resp_->set_already_applied(true);
      auto m = c_->stores->tiles->GetMap(map_id_);
      if (m.ok()) resp_->set_map_version(m->map_version);
      call_.detail += " already_applied=true";
      FinishOnce(Status::Ok());
      return;
    }
    if (!v.ok()) {
      FinishOnce(v.status());
      return;
    }
    resp_->set_map_version(*v);
    resp_->set_tiles_written(written);
    resp_->set_tiles_deleted(deleted);
    call_.detail += " tiles=" + std::to_string(written) + " deleted=" + std::to_string(deleted) +
                    " map_version=" + std::to_string(*v);
    FinishOnce(Status::Ok());
  }

  grpc::CallbackServerContext* ctx_;
  ImportBaseMapResponse* resp_;
  ImportBaseMapRequest req_;
  bool begun_ = false, replace_ = false;
  std::string map_id_, job_id_;
  MapStatic ms_;
  std::set<core::TileKey> keys_;
  std::vector<storage::TileWrite> tiles_;
  uint64_t bytes_ = 0;
};

// ------------------------------------------------------------------------------ WatchJob

bool IsTerminal(storage::JobState s) {
  return s == storage::JobState::kSucceeded || s == storage::JobState::kFailed || s == storage::JobState::kCancelled;
}

class WatchJobReactor final : public StreamReactor<grpc::ServerWriteReactor<JobEvent>> {
 public:
  WatchJobReactor(ServiceContext* c, grpc::CallbackServerContext* ctx, const WatchJobRequest* req)
      : StreamReactor(c, ctx, "WatchJob"), job_id_(req->job_id()) {
    if (!Admit(ctx, Rpc::kWatchJob)) return;
    call_.detail = "job_id=" + job_id_;
    Post([this] { Poll(); });
  }
  void OnWriteDone(bool ok) override {
    if (!ok) {
      FinishOnce(Status::Cancelled("the client went away"));
    } else if (terminal_) {
      FinishOnce(Status::Ok());
    } else {
      PostAfterPoll([this] { Poll(); });
    }
  }
  void OnDone() override { delete this; }

 private:
  void Poll() {
    if (Interrupted()) return;
    if (!checked_) {
      if (Status s = ValidateId(job_id_, "job_id"); !s.ok()) {
        FinishOnce(s);
        return;
      }
    }
    auto j = c_->stores->jobs->Get(job_id_);
    if (!j.ok()) {
      FinishOnce(j.status());
      return;
    }
    if (!checked_) {
      if (principal_.role == Role::kVehicle && j->vehicle_id != principal_.vehicle_id) {
        FinishOnce(Status(StatusCode::kPermissionDenied, "job " + job_id_ + " belongs to another vehicle"));
        return;
      }
      checked_ = true;
    }
    const std::string fp = std::to_string(static_cast<int>(j->state)) + "|" + j->progress.stage + "|" +
                           std::to_string(j->progress.frames_done) + "|" + std::to_string(j->progress.frames_total) +
                           "|" + std::to_string(j->updated_ns) + "|" + (j->cancel_requested ? "c" : "");
    if (fp == last_) {
      PostAfterPoll([this] { Poll(); });
      return;
    }
    last_ = fp;
    ev_.Clear();
    *ev_.mutable_job() = ToProtoNoResult(*j);
    if (Status s = ParseJobResult(*j, ev_.mutable_job()); !s.ok()) {
      FinishOnce(s);
      return;
    }
    terminal_ = IsTerminal(j->state);
    StartWrite(&ev_);
  }

  std::string job_id_;
  bool checked_ = false, terminal_ = false;
  std::string last_;
  JobEvent ev_;
};

// --------------------------------------------------------------------- FetchUpdatedTiles

class FetchTilesReactor final : public StreamReactor<grpc::ServerWriteReactor<TileUpdate>> {
 public:
  FetchTilesReactor(ServiceContext* c, grpc::CallbackServerContext* ctx, const FetchUpdatedTilesRequest* req)
      : StreamReactor(c, ctx, "FetchUpdatedTiles"), req_(req) {
    if (!Admit(ctx, Rpc::kFetchUpdatedTiles)) return;
    Post([this] {
      Status s = Plan();
      if (!s.ok()) {
        FinishOnce(s);
        return;
      }
      SendNext();
    });
  }
  void OnWriteDone(bool ok) override {
    if (!ok) {
      FinishOnce(Status::Cancelled("the client went away"));
    } else if (last_) {
      FinishOnce(Status::Ok());
    } else {
      Post([this] { SendNext(); });
    }
  }
  void OnDone() override { delete this; }

 private:
  Status Plan() {
    HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, c_->GetMap(req_->map_id(), "map_id"));
    HDMAP_ASSIGN_OR_RETURN(MapStatic ms, c_->GetMapStatic(m.map_id, "map_id"));
    HDMAP_ASSIGN_OR_RETURN(auto box, RegionToMapBox(req_->region(), "region", ms.projector));
    if (!TileProfile_IsValid(req_->profile())) return Status::InvalidArgument("profile is not a TileProfile");
    exact_ = req_->profile() == TILE_PROFILE_EXACT;
    if (req_->since_map_version() > m.map_version) {
      return Status::OutOfRange("since_map_version " + std::to_string(req_->since_map_version()) +
                                " is beyond the map's version " + std::to_string(m.map_version));
    }
    if (req_->held_size() > 10000000) return Status::InvalidArgument("held has more than 10^7 tiles");
    watermark_ = m.map_version;  // read before listing: never ahead of what is sent
    const double s = ms.tile_config.tile_size;
    auto in_region = [&](core::TileKey k) { return !box || TileOverlaps(k, s, *box); };
    if (req_->held_size() > 0) {
      std::map<core::TileKey, uint64_t> held;
      for (int i = 0; i < req_->held_size(); ++i) {
        const auto& h = req_->held(i);
        HDMAP_RETURN_IF_ERROR(ValidateTileKey(h.key(), "held[" + std::to_string(i) + "].key"));
        if (!held.emplace(FromProto(h.key()), h.version()).second) {
          return Status::InvalidArgument("held[" + std::to_string(i) + "].key appears twice");
        }
      }
      storage::TileQuery q;
      q.map_id = m.map_id;
      if (box) q.bbox = std::make_pair(core::Vec3(box->min_x, box->min_y, 0), core::Vec3(box->max_x, box->max_y, 0));
      q.include_deleted = true;
      HDMAP_ASSIGN_OR_RETURN(std::vector<storage::TileVersionInfo> tiles, c_->stores->tiles->ListTiles(q));
      for (auto& t : tiles) {
        const auto it = held.find(t.key);
        if (t.deleted) {
          if (it != held.end()) plan_.push_back(std::move(t));
        } else if (it == held.end() || it->second < t.version) {
          plan_.push_back(std::move(t));
        }
      }
    } else {
      HDMAP_ASSIGN_OR_RETURN(std::vector<storage::TileVersionInfo> tiles,
                             c_->stores->tiles->ChangedSince(m.map_id, req_->since_map_version()));
      for (auto& t : tiles) {
        if (!in_region(t.key)) continue;
        if (t.deleted && req_->since_map_version() == 0) continue;  // nothing held: nothing to delete
        plan_.push_back(std::move(t));
      }
    }
    call_.detail = "map_id=" + m.map_id + " held=" + std::to_string(req_->held_size()) +
                   " since=" + std::to_string(req_->since_map_version()) + " tiles=" + std::to_string(plan_.size());
    return Status::Ok();
  }

  void SendNext() {
    if (Interrupted()) return;
    upd_.Clear();
    if (next_ < plan_.size()) {
      const auto& t = plan_[next_++];
      *upd_.mutable_info() = ToProto(t);
      if (!t.deleted) {
        auto blob = c_->TileBlob(req_->map_id(), t.key, t.version, exact_ ? 1 : 2);
        if (!blob.ok()) {
          FinishOnce(blob.status());
          return;
        }
        upd_.set_blob(**blob);
        upd_.set_content_hash(exact_ ? t.exact_hash : t.compact_hash);
      }
    } else {
      upd_.set_done(true);
      upd_.set_map_version(watermark_);
      last_ = true;
    }
    StartWrite(&upd_);
  }

  const FetchUpdatedTilesRequest* req_;
  bool exact_ = false, last_ = false;
  uint64_t watermark_ = 0;
  std::vector<storage::TileVersionInfo> plan_;
  size_t next_ = 0;
  TileUpdate upd_;
};

// ---------------------------------------------------------------------------- WatchTiles

class WatchTilesReactor final : public StreamReactor<grpc::ServerWriteReactor<TileEvent>> {
 public:
  WatchTilesReactor(ServiceContext* c, grpc::CallbackServerContext* ctx, const WatchTilesRequest* req)
      : StreamReactor(c, ctx, "WatchTiles"), req_(req) {
    if (!Admit(ctx, Rpc::kWatchTiles)) return;
    Post([this] {
      Status s = Start();
      if (!s.ok()) {
        FinishOnce(s);
        return;
      }
      Poll();
    });
  }
  void OnWriteDone(bool ok) override {
    if (!ok) {
      FinishOnce(Status::Cancelled("the client went away"));
    } else {
      Post([this] { SendOrWait(); });
    }
  }
  void OnDone() override { delete this; }

 private:
  Status Start() {
    HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, c_->GetMap(req_->map_id(), "map_id"));
    HDMAP_ASSIGN_OR_RETURN(ms_, c_->GetMapStatic(m.map_id, "map_id"));
    HDMAP_ASSIGN_OR_RETURN(box_, RegionToMapBox(req_->region(), "region", ms_.projector));
    if (req_->since_map_version() > m.map_version) {
      return Status::OutOfRange("since_map_version " + std::to_string(req_->since_map_version()) +
                                " is beyond the map's version " + std::to_string(m.map_version));
    }
    watermark_ = req_->since_map_version() != 0 ? req_->since_map_version() : m.map_version;
    call_.detail = "map_id=" + m.map_id + " since=" + std::to_string(watermark_);
    return Status::Ok();
  }

  void Poll() {
    if (Interrupted()) return;
    auto m = c_->stores->tiles->GetMap(req_->map_id());
    if (!m.ok()) {
      FinishOnce(m.status());
      return;
    }
    if (m->map_version > watermark_) {
      auto changed = c_->stores->tiles->ChangedSince(req_->map_id(), watermark_);
      if (!changed.ok()) {
        FinishOnce(changed.status());
        return;
      }
      uint64_t top = m->map_version;
      for (auto& t : *changed) {
        top = std::max(top, t.map_version);
        if (box_ && !TileOverlaps(t.key, ms_.tile_config.tile_size, *box_)) continue;
        queue_.push_back(std::move(t));
      }
      std::stable_sort(queue_.begin(), queue_.end(),
                       [](const auto& a, const auto& b) { return a.map_version < b.map_version; });
      watermark_ = top;
    }
    SendOrWait();
  }

  void SendOrWait() {
    if (Interrupted()) return;
    if (next_ >= queue_.size()) {
      queue_.clear();
      next_ = 0;
      PostAfterPoll([this] { Poll(); });
      return;
    }
    ev_.Clear();
    *ev_.mutable_tile() = ToProto(queue_[next_]);
    ev_.set_map_version(queue_[next_].map_version);
    ++next_;
    StartWrite(&ev_);
  }

  const WatchTilesRequest* req_;
  MapStatic ms_;
  std::optional<MapBoxD> box_;
  uint64_t watermark_ = 0;
  std::vector<storage::TileVersionInfo> queue_;
  size_t next_ = 0;
  TileEvent ev_;
};

}  // namespace

grpc::ServerReadReactor<ImportBaseMapRequest>* NewImportReactor(ServiceContext* ctx, grpc::CallbackServerContext* call,
                                                                ImportBaseMapResponse* resp) {
  return new ImportReactor(ctx, call, resp);
}
grpc::ServerWriteReactor<JobEvent>* NewWatchJobReactor(ServiceContext* ctx, grpc::CallbackServerContext* call,
                                                       const WatchJobRequest* req) {
  return new WatchJobReactor(ctx, call, req);
}
grpc::ServerWriteReactor<TileUpdate>* NewFetchTilesReactor(ServiceContext* ctx, grpc::CallbackServerContext* call,
                                                           const FetchUpdatedTilesRequest* req) {
  return new FetchTilesReactor(ctx, call, req);
}
grpc::ServerWriteReactor<TileEvent>* NewWatchTilesReactor(ServiceContext* ctx, grpc::CallbackServerContext* call,
                                                          const WatchTilesRequest* req) {
  return new WatchTilesReactor(ctx, call, req);
}

}  // namespace hdmap::server
