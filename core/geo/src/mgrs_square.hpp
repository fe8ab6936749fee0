// Private to hdmap_geo: parsing the 100 km MGRS square of an Autoware MGRS map.
#pragma once

#include <string>

#include "hdmap/core/status.hpp"

namespace hdmap::core::geo_internal {

/// A 100 km MGRS square: its UTM zone and hemisphere and its south-west corner (m).
struct MgrsSquare {
  int zone = 0;
  bool northp = true;
  double easting0_m = 0.0;
  double northing0_m = 0.0;
};

/// Parses "54SUE" (zone, latitude band, column letter, row letter; case-insensitive) with
/// GeographicLib::MGRS. Rejects grid-zone-only codes ("54S"), finer squares ("54SUE12"), UPS
/// (polar) squares and malformed codes. Error: INVALID_ARGUMENT naming `mgrs_grid`.
Result<MgrsSquare> ParseMgrsSquare(const std::string& code);

}  // namespace hdmap::core::geo_internal
