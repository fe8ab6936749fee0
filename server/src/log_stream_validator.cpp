#include "log_stream_validator.hpp"

#include <nlohmann/json.hpp>

#include "hdmap/storage/log/log_format.hpp"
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
    : limits_(limits), max_chunk_bytes_(max_chunk_bytes), expected_(std::move(expected)) {}

Status LogStreamValidator::CheckChunk(State* s, uint32_t type, std::string_view payload, uint64_t at) const {
  if (s->end_seen) return AtChunk(at, "data after the end-of-log chunk");
  if ((type & storage::kOptionalChunkBit) != 0) return Status::Ok();  // verified (CRC) and skipped
  switch (static_cast<ChunkType>(type)) {
    case ChunkType::kHeader: {
      if (s->header_seen) return AtChunk(at, "a second header chunk");
      hdmap::v1::DriveLogHeader h;
      if (!h.ParseFromArray(payload.data(), static_cast<int>(payload.size()))) {
        return AtChunk(at, "unparsable DriveLogHeader");
      }
      HDMAP_RETURN_IF_ERROR(storage::ValidateHeader(h, limits_));
      if (!expected_.caller_vehicle_id.empty() && h.vehicle_id() != expected_.caller_vehicle_id) {
        return Status(StatusCode::kPermissionDenied, "the log's header names vehicle '" + h.vehicle_id() +
                                                         "' but this vehicle token may only upload logs of '" +
                                                         expected_.caller_vehicle_id + "'");
      }
      if (h.log_id() != expected_.log_id) return Mismatch("log_id", h.log_id(), expected_.log_id);
      if (h.vehicle_id() != expected_.vehicle_id) return Mismatch("vehicle_id", h.vehicle_id(), expected_.vehicle_id);
      if (h.map_id() != expected_.map_id) return Mismatch("map_id", h.map_id(), expected_.map_id);
      s->header_seen = true;
      for (const auto& sensor : h.sensors()) s->sensors.insert(sensor.id());
      return Status::Ok();
    }
    case ChunkType::kFrame: {
      if (!s->header_seen) return AtChunk(at, "a frame before the header chunk");
      hdmap::v1::DriveLogFrame f;
      if (!f.ParseFromArray(payload.data(), static_cast<int>(payload.size()))) {
        return AtChunk(at, "unparsable DriveLogFrame " + std::to_string(s->frames));
      }
      const std::string where = "frame " + std::to_string(s->frames) + " (offset " + std::to_string(at) + ")";
      HDMAP_RETURN_IF_ERROR(storage::ValidateFrame(f, limits_).WithContext(where));
      if (f.index() != s->frames) {
        return Status::InvalidArgument(where + ": DriveLogFrame.index is " + std::to_string(f.index()) + " (expected " +
                                       std::to_string(s->frames) + ")");
      }
      if (!s->sensors.count(f.sensor_id())) {
        return Status::InvalidArgument(where + ": DriveLogFrame.sensor_id '" + f.sensor_id() +
                                       "' is not declared in the header");
      }
      auto [it, fresh] = s->last_timestamp_ns.emplace(f.sensor_id(), f.timestamp_ns());
      if (!fresh) {
        if (f.timestamp_ns() < it->second) {
          return Status::InvalidArgument(where + ": DriveLogFrame.timestamp_ns " + std::to_string(f.timestamp_ns()) +
                                         " goes back in time for sensor '" + f.sensor_id() + "' (previous " +
                                         std::to_string(it->second) + ")");
        }
        it->second = f.timestamp_ns();
      }
      ++s->frames;
      return Status::Ok();
    }
    case ChunkType::kEnd: {
      if (!s->header_seen) return AtChunk(at, "end-of-log chunk before the header");
      if (payload.size() != storage::kEndChunkPayloadBytes) return AtChunk(at, "end-of-log chunk of wrong size");
      const uint64_t n = storage::GetU64(reinterpret_cast<const unsigned char*>(payload.data()));
      if (n != s->frames) {
        return AtChunk(at,
                       "end chunk counts " + std::to_string(n) + " frames, the log has " + std::to_string(s->frames));
      }
      s->end_seen = true;
      return Status::Ok();
    }
  }
  return AtChunk(at, "unknown chunk type " + std::to_string(type));
}

Status LogStreamValidator::Parse(State* s, size_t* consumed) const {
  size_t pos = 0;
  const auto* bytes = reinterpret_cast<const unsigned char*>(pending_.data());
  const size_t n = pending_.size();
  if (!s->file_header_seen) {
    if (n < storage::kFileHeaderBytes) {
      *consumed = 0;
      return Status::Ok();
    }
    Status st = storage::DecodeFileHeader(bytes);
    if (!st.ok()) return Status::InvalidArgument("drive log file header: " + st.message());
    s->file_header_seen = true;
    pos = storage::kFileHeaderBytes;
    s->boundary += storage::kFileHeaderBytes;
  }
  while (n - pos >= storage::kChunkHeaderBytes) {
    const uint64_t at = s->boundary;
    if (s->end_seen) return AtChunk(at, "data after the end-of-log chunk");
    auto h = storage::DecodeChunkHeader(bytes + pos);
    if (!h.ok()) return AtChunk(at, h.status().message());
    if (h->payload_bytes > max_chunk_bytes_) {
      return AtChunk(at, "oversized: " + std::to_string(h->payload_bytes) + " bytes (limits.max_frame_bytes " +
                             std::to_string(max_chunk_bytes_) + ")");
    }
    const size_t total = storage::kChunkHeaderBytes + h->payload_bytes;
    if (n - pos < total) break;  // incomplete: wait for more bytes
    const unsigned char* payload = bytes + pos + storage::kChunkHeaderBytes;
    if (storage::Crc32(payload, h->payload_bytes) != h->payload_crc) {
      return Status::DataLoss("drive log chunk at offset " + std::to_string(at) + ": crc mismatch (payload)");
    }
    HDMAP_RETURN_IF_ERROR(
        CheckChunk(s, h->type, std::string_view(reinterpret_cast<const char*>(payload), h->payload_bytes), at));
    pos += total;
    s->boundary += total;
  }
  if (s->end_seen && pos < n) return AtChunk(s->boundary, "data after the end-of-log chunk");
  *consumed = pos;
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
  j["format"] = "hdmap-upload-checkpoint-1";
  j["boundary"] = state_.boundary;
  j["file_header_seen"] = state_.file_header_seen;
  j["header_seen"] = state_.header_seen;
  j["end_seen"] = state_.end_seen;
  j["frames"] = state_.frames;
  j["sensors"] = state_.sensors;
  j["last_timestamp_ns"] = state_.last_timestamp_ns;
  j["log_id"] = expected_.log_id;
  return j.dump();
}

Status LogStreamValidator::Restore(std::string_view checkpoint) {
  State s;
  try {
    const auto j = nlohmann::json::parse(checkpoint);
    if (j.at("format").get<std::string>() != "hdmap-upload-checkpoint-1") {
      return Status::DataLoss("upload checkpoint: unknown format");
    }
    if (j.at("log_id").get<std::string>() != expected_.log_id) {
      return Status::DataLoss("upload checkpoint: belongs to another log");
    }
    s.boundary = j.at("boundary").get<uint64_t>();
    s.file_header_seen = j.at("file_header_seen").get<bool>();
    s.header_seen = j.at("header_seen").get<bool>();
    s.end_seen = j.at("end_seen").get<bool>();
    s.frames = j.at("frames").get<uint64_t>();
    s.sensors = j.at("sensors").get<std::set<std::string>>();
    s.last_timestamp_ns = j.at("last_timestamp_ns").get<std::map<std::string, int64_t>>();
  } catch (const nlohmann::json::exception& e) {
    return Status::DataLoss(std::string("upload checkpoint: ") + e.what());
  }
  if (s.boundary > expected_.size_bytes) return Status::DataLoss("upload checkpoint: beyond the upload's size");
  state_ = std::move(s);
  pending_.clear();
  have_next_ = false;
  return Status::Ok();
}

}  // namespace hdmap::server
