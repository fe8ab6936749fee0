// Map geo-referencing on the server side: hdmap.v1.Projection <-> core::ProjectorInfo, and
// query regions in lat/lon turned into map-frame boxes. The stored form (MapInfo.projector_yaml,
// the text of an Autoware map_projector_info.yaml) is storage's codec,
// hdmap/storage/projector_yaml.hpp, the same one the tools use for the file.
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
