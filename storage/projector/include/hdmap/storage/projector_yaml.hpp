/// @file projector_yaml.hpp
/// @brief Autoware's `map_projector_info.yaml` as text <-> `core::ProjectorInfo`: the one codec
/// for a map's geo-referencing, used by the server (MapInfo.projector_yaml is stored in this
/// form) and by the tools (the file beside `pointcloud_map.pcd`; hdmap/tools/map_projector_yaml.hpp
/// adds reading and writing files on top).
///
/// Accepted keys (Autoware's autoware_map_projection_loader README):
/// ```yaml
/// projector_type: LocalCartesianUTM   # Local | LocalCartesian | LocalCartesianUTM | MGRS | TransverseMercator
/// vertical_datum: WGS84               # WGS84 | EGM2008; optional, default WGS84
/// map_origin:                         # LocalCartesian, LocalCartesianUTM, TransverseMercator: required
///   latitude: 35.6762                 # [deg], required
///   longitude: 139.6503               # [deg], required
///   altitude: 0.0                     # [m] in vertical_datum, optional (default 0)
/// mgrs_grid: 54SUE                    # MGRS: required
/// scale_factor: 0.9996                # TransverseMercator: optional (default 0.9996)
/// ```
/// Strict, unlike Autoware's loader: an unknown or duplicate key, a missing required key, a
/// value of the wrong kind, or a key the projector type does not use fails with INVALID_ARGUMENT
/// naming the key (`map_origin.latitude`). One tolerance for files written by other tools:
/// `scale_factor` may appear with a type that ignores it if it equals the value Autoware forces
/// (0.9996 for LocalCartesianUTM and MGRS, 1.0 for Local and LocalCartesian).
///
/// Text only, no file access; errors are Status values and yaml-cpp exceptions never escape.
#pragma once

#include <string>

#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::storage {

/// Parses the YAML text and validates it (core::ValidateProjectorInfo). Errors: INVALID_ARGUMENT,
/// the message starting "map_projector_info.yaml: ".
Result<core::ProjectorInfo> ParseProjectorInfoYaml(const std::string& text);

/// Writes the keys the projector type uses, in Autoware's README order, with numbers in their
/// shortest exact decimal form (so ParseProjectorInfoYaml returns an equal ProjectorInfo).
/// map_origin.altitude is always written (Autoware's current loader ignores it; see docs/geo.md).
std::string ProjectorInfoToYaml(const core::ProjectorInfo& info);

}  // namespace hdmap::storage
