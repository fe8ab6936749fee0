#include "log_stream_validator.hpp"

#include <nlohmann/json.hpp>

#include "hdmap/logformat/log_format.hpp"
#include "hdmap/v1/drive_log.pb.h"

namespace hdmap::server {
namespace {

using storage::ChunkType;

Status AtChunk(uint64_t offset, const std::string& what) {
  return Status::InvalidArgument("drive log chunk at offset " + std::to_string(offset) + ": " + what);
}

Status Mismatch(const std::string& field, const std::string& got, const std::string& expected) {
  return Status::InvalidArgument("DriveLogHeader." + field + " is '" + got + "' but the upload announced '" + expected +
                                 "' (begin." + field + ")");
}

}  // namespace

LogStreamValidator::LogStreamValidator(const storage::FrameLimits& limits, uint64_t max_chunk_bytes,
                                       ExpectedLog expected)
    : limits_(limits), max_chunk_bytes_(max_chunk_bytes), expected_(std::move(expected)) {
  state_.rules = storage::DriveLogValidator(limits_);
}

Status LogStreamValidator::CheckChunk(State* s, const storage::ChunkView& chunk) const {
  if (s->rules.end_seen()) return Status::InvalidArgument("data after the end-of-log chunk");
  if ((chunk.type & storage::kOptionalChunkBit) != 0) return Status::Ok();  // verified (CRC) and skipped
  switch (static_cast<ChunkType>(chunk.type)) {
    case ChunkType::kHeader: {
      hdmap::v1::DriveLogHeader h;
      if (!h.ParseFromArray(chunk.payload.data(), static_cast<int>(chunk.payload.size()))) {
        return Status::InvalidArgument("unparsable DriveLogHeader");
      }
      HDMAP_RETURN_IF_ERROR(s->rules.CheckHeader(h));
      if (!expected_.caller_vehicle_id.empty() && h.vehicle_id() != expected_.caller_vehicle_id) {
        return Status(StatusCode::kPermissionDenied, "the log's header names vehicle '" + h.vehicle_id() +
                                                         "' but this vehicle token may only upload logs of '" +
                                                         expected_.caller_vehicle_id + "'");
      }
      if (h.log_id() != expected_.log_id) return Mismatch("log_id", h.log_id(), expected_.log_id);
      if (h.vehicle_id() != expected_.vehicle_id) return Mismatch("vehicle_id", h.vehicle_id(), expected_.vehicle_id);
      if (h.map_id() != expected_.map_id) return Mismatch("map_id", h.map_id(), expected_.map_id);
      return Status::Ok();
    }
    case ChunkType::kFrame: {
      hdmap::v1::DriveLogFrame f;
      if (!f.ParseFromArray(chunk.payload.data(), static_cast<int>(chunk.payload.size()))) {
        return Status::InvalidArgument("unparsable DriveLogFrame " + std::to_string(s->rules.frames_checked()));
      }
      return s->rules.CheckFrame(f);
    }
    case ChunkType::kEnd: {
      if (chunk.payload.size() != storage::kEndChunkPayloadBytes) {
        return Status::InvalidArgument("end-of-log chunk of wrong size");
      }
      return s->rules.CheckEnd(storage::GetU64(reinterpret_cast<const unsigned char*>(chunk.payload.data())));
    }
  }
  return Status::InvalidArgument("unknown chunk type " + std::to_string(chunk.type));
}

Status LogStreamValidator::Parse(State* s, size_t* consumed) const {
  auto n = storage::ScanChunks(
      pending_, &s->boundary, max_chunk_bytes_, [&](const storage::ChunkView& chunk) { return CheckChunk(s, chunk); },
      "limits.max_frame_bytes");
  if (!n.ok()) return Status(n.status().code(), "drive log " + n.status().message());
  if (s->rules.end_seen() && *n < pending_.size()) {
    return AtChunk(s->boundary, "data after the end-of-log chunk");
  }
  *consumed = *n;
  return Status::Ok();
}

Status LogStreamValidator::Feed(std::string_view data) {
  Rollback();
  if (offset() + data.size() > expected_.size_bytes) {
    return Status::InvalidArgument("chunk ends at byte " + std::to_string(offset() + data.size()) +
                                   ", beyond the announced size (begin.size_bytes " +
                                   std::to_string(expected_.size_bytes) + ")");
  }
  rollback_size_ = pending_.size();
  pending_.append(data.data(), data.size());
  State s = state_;
  size_t consumed = 0;
  Status st = Parse(&s, &consumed);
  if (!st.ok()) {
    pending_.resize(rollback_size_);
    return st;
  }
  if (pending_.size() - consumed > storage::kChunkHeaderBytes + max_chunk_bytes_) {
    pending_.resize(rollback_size_);
    return Status::InvalidArgument("drive log chunk at offset " + std::to_string(s.boundary) + " exceeds " +
                                   "limits.max_frame_bytes");
  }
  next_ = std::move(s);
  next_consumed_ = consumed;
  have_next_ = true;
  return Status::Ok();
}

void LogStreamValidator::Commit() {
  if (!have_next_) return;
  state_ = std::move(next_);
  pending_.erase(0, next_consumed_);
  have_next_ = false;
}

void LogStreamValidator::Rollback() {
  if (!have_next_) return;
  pending_.resize(rollback_size_);
  have_next_ = false;
}

std::string LogStreamValidator::Checkpoint() const {
  nlohmann::json j;
  j["format"] = "hdmap-upload-checkpoint-2";
  j["log_id"] = expected_.log_id;
  j["boundary"] = state_.boundary;
  j["rules"] = state_.rules.SaveState();
  return j.dump();
}

Status LogStreamValidator::Restore(std::string_view checkpoint) {
  State s;
  s.rules = storage::DriveLogValidator(limits_);
  try {
    const auto j = nlohmann::json::parse(checkpoint);
    if (!j.is_object() || j.at("format").get<std::string>() != "hdmap-upload-checkpoint-2") {
      return Status::DataLoss("upload checkpoint: unknown format");
    }
    if (j.at("log_id").get<std::string>() != expected_.log_id) {
      return Status::DataLoss("upload checkpoint: belongs to another log");
    }
    s.boundary = j.at("boundary").get<uint64_t>();
    HDMAP_RETURN_IF_ERROR(s.rules.RestoreState(j.at("rules").get<std::string>()).WithContext("upload checkpoint"));
  } catch (const nlohmann::json::exception& e) {
    return Status::DataLoss(std::string("upload checkpoint: ") + e.what());
  }
  if (s.boundary > expected_.size_bytes) return Status::DataLoss("upload checkpoint: beyond the upload's size");
  if (s.boundary > 0 && s.boundary < storage::kFileHeaderBytes) {
    return Status::DataLoss("upload checkpoint: inside the file header");
  }
  state_ = std::move(s);
  pending_.clear();
  have_next_ = false;
  return Status::Ok();
}

}  // namespace hdmap::server
