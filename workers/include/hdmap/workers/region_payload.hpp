/// @file region_payload.hpp
/// @brief The workers' per-region payload, persisted as storage::ChangeRegion::held_evidence:
/// the tracked region's cells with their log counts, its status and supporting/contradicting
/// logs (what the ChangeLedger needs to continue across jobs), and the evidence held aside for it
/// (static points of the logs that saw the change, as exact-profile tiles), merged into the map
/// when the region is applied. A versioned format ("HDRGN1", little-endian, length-checked;
/// golden file in tests/workers/golden): a payload that does not parse is DATA_LOSS.
#pragma once

#include <map>
#include <string>

#include "hdmap/core/change/change_regions.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::workers {

struct RegionPayload {
  core::TrackedRegion region;
  std::map<core::TileKey, std::string> held_tiles;  // exact-profile blobs of the held points
  bool applied = false;                             // merged into the published map
};

std::string EncodeRegionPayload(const RegionPayload& p);
Result<RegionPayload> DecodeRegionPayload(std::string_view bytes);

}  // namespace hdmap::workers
