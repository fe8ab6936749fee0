#include <cstdlib>
#include <string_view>

#include <google/protobuf/stubs/logging.h>

#include "fuzz_targets.hpp"
#include "log_repack.hpp"
#include "log_stream_validator.hpp"

namespace hdmap::fuzz {
namespace {

// The ids the corpus logs carry (tests/storage/log_test_util.hpp MakeHeader).
server::ExpectedLog Expected(uint64_t size) {
  server::ExpectedLog e;
  e.log_id = "log-0001";
  e.vehicle_id = "veh-7";
  e.map_id = "map-a";
  e.size_bytes = size;
  return e;
}

}  // namespace

int UploadStreamOneInput(const uint8_t* data, size_t size) {
  // Invalid UTF-8 in a string field is a parse failure; protobuf also logs it, once per input.
  static const bool quiet = (google::protobuf::SetLogHandler(nullptr), true);
  (void)quiet;
  if (size < 2) return 0;
  uint32_t seed = static_cast<uint32_t>(data[0]) << 8 | data[1];
  const std::string bytes = RepackLog(std::string_view(reinterpret_cast<const char*>(data) + 2, size - 2));
  const std::string_view log(bytes);
  const storage::FrameLimits limits;
  const uint64_t max_chunk = 1u << 22;
  server::LogStreamValidator v(limits, max_chunk, Expected(log.size()));
  size_t at = 0;
  uint64_t last_boundary = 0;
  while (at < log.size()) {
    seed = seed * 1103515245u + 12345u;
    const size_t piece = std::min<size_t>(log.size() - at, 1 + (seed >> 16) % 4096);
    if (!v.Feed(log.substr(at, piece)).ok()) {
      v.Rollback();
      break;
    }
    v.Commit();
    at += piece;
    if (v.boundary() != last_boundary) {
      // A checkpoint restores into a fresh validator at the same boundary.
      last_boundary = v.boundary();
      server::LogStreamValidator restored(limits, max_chunk, Expected(log.size()));
      if (!restored.Restore(v.Checkpoint()).ok() || restored.boundary() != v.boundary()) std::abort();
    }
  }
  // Damaged checkpoints are refused, never trusted.
  server::LogStreamValidator other(limits, max_chunk, Expected(log.size()));
  (void)other.Restore(log.substr(0, std::min<size_t>(log.size(), 512)));
  return 0;
}

}  // namespace hdmap::fuzz

#ifdef HDMAP_FUZZ_ENTRY
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return hdmap::fuzz::UploadStreamOneInput(data, size);
}
#endif
