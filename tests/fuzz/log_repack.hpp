// Drive-log bytes for the fuzz targets. Random mutations of a log almost never keep its CRCs
// right, so a fuzzer mutating raw log bytes stops at the framing. The targets read their input
// in one of two modes chosen by its first byte:
//   mode byte % 8 == 0: raw log bytes (the framing and CRC checks are fuzzed);
//   otherwise:          chunk records `u8 type | u32 length (LE, capped at what is left) | payload`
//                       that RepackLog encodes into a log with a valid file header and CRCs, so
//                       mutations reach the header, frame and point parsers behind them.
// Record types: 1 header, 2 frame, 3 end, 4 an optional chunk (bit 31 set); others as given.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace hdmap::fuzz {

/// The log bytes an input stands for (see above).
std::string RepackLog(std::string_view input);
/// The structured-mode input (mode byte 1) of a well-formed log: for seeding. Empty if `log` is
/// not one (bad header or framing).
std::string RecordsOf(std::string_view log);

}  // namespace hdmap::fuzz
