// LogStreamValidator: checks the bytes of a drive-log upload as they arrive, chunk by chunk, before
// they are stored, so nothing invalid is ever acknowledged: a bad chunk, a NaN fix, an absurd
// timestamp, an oversized frame, a header naming another vehicle. It adds only the upload's own
// rules (the header names the announced log, vehicle and map; nothing beyond the announced size)
// to storage/log's framing (ScanChunks) and message rules (DriveLogValidator). Bytes arrive in
// arbitrary pieces; a chunk split across pieces is held (at most limits.max_frame_bytes) until
// complete.
//
// Two-phase: Feed() checks a piece against a tentative state and leaves the validator unchanged
// on error; Commit() adopts it once the bytes are durable, Rollback() drops it otherwise.
// The state at the last complete chunk (the "boundary") serializes to a small checkpoint, so a
// restarted server resumes validating at that boundary (the client re-sends from there).
// Not thread-safe.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"
#include "hdmap/logformat/log_format.hpp"
#include "hdmap/storage/log/log_validation.hpp"

namespace hdmap::server {

struct ExpectedLog {
  std::string log_id, vehicle_id, map_id;  ///< the header must name exactly these
  /// Non-empty for vehicle tokens: a header naming another vehicle is PERMISSION_DENIED.
  std::string caller_vehicle_id;
  uint64_t size_bytes = 0;  ///< the announced file size: nothing beyond it
};

class LogStreamValidator {
 public:
  LogStreamValidator(const storage::FrameLimits& limits, uint64_t max_chunk_bytes, ExpectedLog expected);

  /// Bytes validated so far (the next byte expected is at this offset).
  uint64_t offset() const { return state_.boundary + pending_.size(); }
  /// End of the last complete chunk (checkpoints are taken here).
  uint64_t boundary() const { return state_.boundary; }
  /// The whole log was seen: file header, header chunk, frames, end chunk, and nothing pending.
  bool complete() const { return state_.rules.end_seen() && pending_.empty(); }
  uint64_t frames() const { return state_.rules.frames_checked(); }

  /// Checks `data` = bytes [offset(), offset() + size). Errors: INVALID_ARGUMENT naming the
  /// field or chunk, PERMISSION_DENIED (another vehicle's log), DATA_LOSS (a CRC mismatch).
  /// The validator is unchanged until Commit(); a failed Feed needs no Rollback.
  Status Feed(std::string_view data);
  void Commit();
  void Rollback();

  /// The state at boundary() as bytes (JSON), and its inverse. Restore errors: DATA_LOSS (the
  /// validator unchanged).
  std::string Checkpoint() const;
  Status Restore(std::string_view checkpoint);

 private:
  struct State {
    uint64_t boundary = 0;  // the file header and every chunk before this offset were checked
    storage::DriveLogValidator rules;
  };
  // Checks the complete chunks at the start of pending_ against `s`; `consumed` = bytes used.
  Status Parse(State* s, size_t* consumed) const;
  Status CheckChunk(State* s, const storage::ChunkView& chunk) const;

  storage::FrameLimits limits_;
  uint64_t max_chunk_bytes_;
  ExpectedLog expected_;
  State state_;          // at the boundary (committed)
  std::string pending_;  // committed bytes after the boundary (an incomplete chunk)
  // Tentative result of the last successful Feed.
  bool have_next_ = false;
  State next_;
  size_t next_consumed_ = 0;  // bytes of pending_ (after appending) that complete chunks
  size_t rollback_size_ = 0;  // pending_.size() before the Feed
};

}  // namespace hdmap::server
