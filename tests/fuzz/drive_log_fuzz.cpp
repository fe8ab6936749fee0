#include <string_view>

#include <google/protobuf/stubs/logging.h>

#include "fuzz_targets.hpp"
#include "hdmap/storage/log/frame_geometry.hpp"
#include "hdmap/storage/log/log_reader.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "log_repack.hpp"

namespace hdmap::fuzz {

int DriveLogOneInput(const uint8_t* data, size_t size) {
  // Invalid UTF-8 in a string field is a parse failure; protobuf also logs it, once per input.
  static const bool quiet = (google::protobuf::SetLogHandler(nullptr), true);
  (void)quiet;
  storage::LogReaderConfig rc;
  rc.max_chunk_bytes = 1u << 22;  // a forged length must cost nothing (the reader grows as bytes arrive)
  const std::string log = RepackLog(std::string_view(reinterpret_cast<const char*>(data), size));
  auto reader = storage::LogReader::FromBytes(log, rc);
  if (!reader.ok()) return 0;
  auto header = (*reader)->ReadHeader();
  if (!header.ok()) return 0;
  storage::DriveLogValidator validator;
  if (!validator.CheckHeader(*header).ok()) return 0;
  const storage::SensorRig rig = storage::SensorRig::FromHeader(*header);
  storage::FramePointOptions po;
  po.min_range_m = 0.5;
  po.max_range_m = 200;
  core::VehicleMotion motion;
  storage::LidarScan scratch;
  core::Points pts;
  hdmap::v1::DriveLogFrame frame;
  for (int i = 0; i < 64; ++i) {
    auto have = (*reader)->Next(&frame);
    if (!have.ok() || !*have) break;
    if (!validator.CheckFrame(frame).ok()) break;
    motion = storage::FrameMotion(frame, nullptr, motion);
    (void)storage::FramePoints(frame, rig, po, motion, &pts, &scratch);
  }
  return 0;
}

}  // namespace hdmap::fuzz

#ifdef HDMAP_FUZZ_ENTRY
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return hdmap::fuzz::DriveLogOneInput(data, size);
}
#endif
