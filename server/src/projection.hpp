// Map geo-referencing on the server side: hdmap.v1.Projection <-> core::ProjectorInfo, the
// stored form (MapInfo.projector_yaml: the text of an Autoware map_projector_info.yaml, so any
// reader of that file, e.g. tools/common's, reads it back), and query regions in lat/lon turned
// into map-frame boxes.
//
// Why a second YAML reader/writer next to tools/common/map_projector_yaml: the layering table
// forbids server/ to include hdmap/tools/. This one writes the same keys and reads back only
// what it (or Autoware's format) writes, strictly.
#pragma once

#include <optional>
#include <string>

#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/v1/geometry.pb.h"
#include "hdmap/v1/maps.pb.h"

namespace hdmap::server {

/// Errors: INVALID_ARGUMENT naming the field under `field` (e.g. "projection.origin_latitude_deg").
Result<core::ProjectorInfo> ProjectionFromProto(const hdmap::v1::Projection& p, const std::string& field);
hdmap::v1::Projection ProjectionToProto(const core::ProjectorInfo& info);

std::string ProjectorInfoToYamlText(const core::ProjectorInfo& info);
/// Errors: INVALID_ARGUMENT (DATA_LOSS is the caller's choice for stored text).
Result<core::ProjectorInfo> ProjectorInfoFromYamlText(const std::string& text);

/// An x/y box in the map frame.
struct MapBoxD {
  double min_x = 0, min_y = 0, max_x = 0, max_y = 0;
};

/// Validates a region (finite, ordered, lat/lon in range; errors INVALID_ARGUMENT naming
/// `field`) and converts it: nullopt for an unset region (the whole map). A lat/lon box becomes
/// the envelope of its corners and edge midpoints in the map frame (FAILED_PRECONDITION when the
/// map is not geo-referenced).
Result<std::optional<MapBoxD>> RegionToMapBox(const hdmap::v1::Region& region, const std::string& field,
                                              const core::ProjectorInfo& projector);

}  // namespace hdmap::server
