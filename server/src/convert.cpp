#include "convert.hpp"

#include "hdmap/workers/region_payload.hpp"

namespace hdmap::server {

hdmap::v1::TileKey ToProto(core::TileKey k) {
  hdmap::v1::TileKey p;
  p.set_ix(k.ix);
  p.set_iy(k.iy);
  return p;
}

core::TileKey FromProto(const hdmap::v1::TileKey& k) { return core::TileKey{k.ix(), k.iy()}; }

hdmap::v1::TileLayout ToProto(const core::TileConfig& c) {
  hdmap::v1::TileLayout p;
  p.set_tile_size_m(c.tile_size);
  for (double r : c.ndt_resolutions) p.add_ndt_resolutions_m(r);
  p.set_evidence_resolution_m(c.evidence_resolution);
  return p;
}

hdmap::v1::ReviewPolicy ToProto(storage::ReviewPolicy p) {
  return p == storage::ReviewPolicy::kReview ? hdmap::v1::REVIEW_POLICY_REVIEW : hdmap::v1::REVIEW_POLICY_AUTO_MERGE;
}

hdmap::v1::MapInfo ToProtoNoProjection(const storage::MapInfo& m) {
  hdmap::v1::MapInfo p;
  p.set_map_id(m.map_id);
  *p.mutable_tile_layout() = ToProto(m.tile_config);
  p.mutable_settings()->set_review_policy(ToProto(m.review_policy));
  p.mutable_settings()->set_confirmations_k(m.confirmations_k);
  p.set_created_ns(m.created_ns);
  p.set_map_version(m.map_version);
  return p;
}

hdmap::v1::TileInfo ToProto(const storage::TileVersionInfo& t) {
  hdmap::v1::TileInfo p;
  *p.mutable_key() = ToProto(t.key);
  p.set_version(t.version);
  p.set_map_version(t.map_version);
  p.set_job_id(t.job_id);
  p.set_deleted(t.deleted);
  p.set_compact_hash(t.compact_hash);
  p.set_exact_hash(t.exact_hash);
  p.set_compact_bytes(t.compact_bytes);
  p.set_exact_bytes(t.exact_bytes);
  p.set_created_ns(t.created_ns);
  return p;
}

hdmap::v1::UploadState ToProto(storage::UploadState s) {
  switch (s) {
    case storage::UploadState::kOpen:
      return hdmap::v1::UPLOAD_OPEN;
    case storage::UploadState::kCommitted:
      return hdmap::v1::UPLOAD_COMMITTED;
    case storage::UploadState::kExpired:
      return hdmap::v1::UPLOAD_EXPIRED;
  }
  return hdmap::v1::UPLOAD_STATE_UNSPECIFIED;
}

hdmap::v1::UploadInfo ToProto(const storage::UploadInfo& u) {
  hdmap::v1::UploadInfo p;
  p.set_upload_id(u.upload_id);
  p.set_log_id(u.request.log_id);
  p.set_vehicle_id(u.request.vehicle_id);
  p.set_map_id(u.request.map_id);
  p.set_size_bytes(u.request.size_bytes);
  p.set_sha256_hex(u.request.sha256_hex);
  p.set_state(ToProto(u.state));
  p.set_durable_offset(u.durable_offset);
  p.set_job_id(u.job_id);
  p.set_created_ns(u.created_ns);
  p.set_updated_ns(u.updated_ns);
  return p;
}

hdmap::v1::JobState ToProto(storage::JobState s) {
  switch (s) {
    case storage::JobState::kQueued:
      return hdmap::v1::JOB_QUEUED;
    case storage::JobState::kRunning:
      return hdmap::v1::JOB_RUNNING;
    case storage::JobState::kSucceeded:
      return hdmap::v1::JOB_SUCCEEDED;
    case storage::JobState::kFailed:
      return hdmap::v1::JOB_FAILED;
    case storage::JobState::kCancelled:
      return hdmap::v1::JOB_CANCELLED;
  }
  return hdmap::v1::JOB_STATE_UNSPECIFIED;
}

std::optional<storage::JobState> FromProto(hdmap::v1::JobState s) {
  switch (s) {
    case hdmap::v1::JOB_QUEUED:
      return storage::JobState::kQueued;
    case hdmap::v1::JOB_RUNNING:
      return storage::JobState::kRunning;
    case hdmap::v1::JOB_SUCCEEDED:
      return storage::JobState::kSucceeded;
    case hdmap::v1::JOB_FAILED:
      return storage::JobState::kFailed;
    case hdmap::v1::JOB_CANCELLED:
      return storage::JobState::kCancelled;
    default:
      return std::nullopt;
  }
}

hdmap::v1::JobKind ToProto(storage::JobKind k) {
  switch (k) {
    case storage::JobKind::kDriveLog:
      return hdmap::v1::JOB_KIND_DRIVE_LOG;
    case storage::JobKind::kReviewApply:
      return hdmap::v1::JOB_KIND_REVIEW_APPLY;
    case storage::JobKind::kRevert:
      return hdmap::v1::JOB_KIND_REVERT;
  }
  return hdmap::v1::JOB_KIND_UNSPECIFIED;
}

hdmap::v1::Job ToProtoNoResult(const storage::Job& j) {
  hdmap::v1::Job p;
  p.set_job_id(j.job_id);
  p.set_map_id(j.map_id);
  p.set_log_id(j.log_id);
  p.set_vehicle_id(j.vehicle_id);
  p.set_kind(ToProto(j.kind));
  p.set_target_id(j.target_id);
  p.set_state(ToProto(j.state));
  p.set_attempts(j.attempts);
  p.mutable_progress()->set_stage(j.progress.stage);
  p.mutable_progress()->set_frames_done(j.progress.frames_done);
  p.mutable_progress()->set_frames_total(j.progress.frames_total);
  p.mutable_progress()->set_eta_s(j.progress.eta_s);
  p.set_error(j.error);
  p.set_cancel_requested(j.cancel_requested);
  p.set_created_ns(j.created_ns);
  p.set_updated_ns(j.updated_ns);
  return p;
}

Status ParseJobResult(const storage::Job& j, hdmap::v1::Job* out) {
  if (j.result.empty()) return Status::Ok();
  if (!out->mutable_result()->ParseFromString(j.result)) {
    out->clear_result();
    return Status::DataLoss("job " + j.job_id + ": its stored result is not a hdmap.v1.JobResult");
  }
  return Status::Ok();
}

hdmap::v1::ChangeType ToProto(storage::ChangeType t) {
  switch (t) {
    case storage::ChangeType::kAdded:
      return hdmap::v1::CHANGE_ADDED;
    case storage::ChangeType::kRemoved:
      return hdmap::v1::CHANGE_REMOVED;
    case storage::ChangeType::kChanged:
      return hdmap::v1::CHANGE_CHANGED;
  }
  return hdmap::v1::CHANGE_TYPE_UNSPECIFIED;
}

hdmap::v1::RegionState ToProto(storage::RegionState s) {
  return s == storage::RegionState::kConfirmed ? hdmap::v1::REGION_CONFIRMED : hdmap::v1::REGION_CANDIDATE;
}

hdmap::v1::ReviewState ToProto(storage::ReviewState s) {
  switch (s) {
    case storage::ReviewState::kPending:
      return hdmap::v1::REVIEW_PENDING;
    case storage::ReviewState::kAccepted:
      return hdmap::v1::REVIEW_ACCEPTED;
    case storage::ReviewState::kRejected:
      return hdmap::v1::REVIEW_REJECTED;
  }
  return hdmap::v1::REVIEW_STATE_UNSPECIFIED;
}

std::optional<storage::ChangeType> FromProto(hdmap::v1::ChangeType t) {
  switch (t) {
    case hdmap::v1::CHANGE_ADDED:
      return storage::ChangeType::kAdded;
    case hdmap::v1::CHANGE_REMOVED:
      return storage::ChangeType::kRemoved;
    case hdmap::v1::CHANGE_CHANGED:
      return storage::ChangeType::kChanged;
    default:
      return std::nullopt;
  }
}

std::optional<storage::RegionState> FromProto(hdmap::v1::RegionState s) {
  switch (s) {
    case hdmap::v1::REGION_CANDIDATE:
      return storage::RegionState::kCandidate;
    case hdmap::v1::REGION_CONFIRMED:
      return storage::RegionState::kConfirmed;
    default:
      return std::nullopt;
  }
}

std::optional<storage::ReviewState> FromProto(hdmap::v1::ReviewState s) {
  switch (s) {
    case hdmap::v1::REVIEW_PENDING:
      return storage::ReviewState::kPending;
    case hdmap::v1::REVIEW_ACCEPTED:
      return storage::ReviewState::kAccepted;
    case hdmap::v1::REVIEW_REJECTED:
      return storage::ReviewState::kRejected;
    default:
      return std::nullopt;
  }
}

namespace {
void SetVec(const core::Vec3& v, hdmap::v1::Vec3* p) {
  p->set_x(v.x());
  p->set_y(v.y());
  p->set_z(v.z());
}
}  // namespace

hdmap::v1::ChangeRegion ToProto(const storage::ChangeRegion& r) {
  hdmap::v1::ChangeRegion p;
  p.set_region_id(r.region_id);
  p.set_map_id(r.map_id);
  p.set_type(ToProto(r.type));
  SetVec(r.bbox_min, p.mutable_bbox_min());
  SetVec(r.bbox_max, p.mutable_bbox_max());
  p.set_volume_m3(r.volume_m3);
  p.set_confidence(r.confidence);
  p.set_centroid_lat_deg(r.centroid_lat_deg);
  p.set_centroid_lon_deg(r.centroid_lon_deg);
  for (const auto& k : r.tiles) *p.add_tiles() = ToProto(k);
  p.set_supporting_frames(r.supporting_frames);
  p.set_supporting_logs(r.supporting_logs);
  p.set_state(ToProto(r.state));
  p.set_review(ToProto(r.review));
  p.set_review_comment(r.review_comment);
  p.set_reviewer(r.reviewer);
  for (const auto& j : r.job_ids) p.add_job_ids(j);
  p.set_first_seen_ns(r.first_seen_ns);
  p.set_last_seen_ns(r.last_seen_ns);
  return p;
}

Result<hdmap::v1::RegionEvidence> EvidenceToProto(const storage::ChangeRegion& r, double cell_size_m, bool held_tiles) {
  hdmap::v1::RegionEvidence e;
  e.set_cell_size_m(cell_size_m);
  if (r.held_evidence.empty()) return e;
  auto payload = workers::DecodeRegionPayload(r.held_evidence);
  if (!payload.ok()) {
    return Status::DataLoss("region " + r.region_id +
                            ": its stored evidence does not decode: " + payload.status().message());
  }
  for (const auto& l : payload->region.supporting_logs) e.add_supporting_log_ids(l);
  for (const auto& l : payload->region.contradicting_logs) e.add_contradicting_log_ids(l);
  for (const auto& c : payload->region.cells) {
    auto* cell = e.add_cells();
    cell->set_x(static_cast<int32_t>(c.key.x()));
    cell->set_y(static_cast<int32_t>(c.key.y()));
    cell->set_z(static_cast<int32_t>(c.key.z()));
    cell->set_logs(c.logs);
  }
  for (const auto& [key, blob] : payload->held_tiles) {
    auto* t = e.add_held_tiles();
    *t->mutable_key() = ToProto(key);
    if (held_tiles) t->set_exact_blob(blob);
  }
  e.set_applied(payload->applied);
  return e;
}

hdmap::v1::ChangeReport ToProto(const storage::ChangeReport& r) {
  hdmap::v1::ChangeReport p;
  p.set_report_id(r.report_id);
  p.set_map_id(r.map_id);
  p.set_job_id(r.job_id);
  p.set_created_ns(r.created_ns);
  for (const auto& g : r.regions) *p.add_regions() = ToProto(g);
  p.set_summary_json(r.summary_json);
  return p;
}

}  // namespace hdmap::server
