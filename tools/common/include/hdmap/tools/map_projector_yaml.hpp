/// @file map_projector_yaml.hpp
/// @brief Reading and writing Autoware's `map_projector_info.yaml` (the file beside
/// `pointcloud_map.pcd` in an Autoware map directory) as a `core::ProjectorInfo`.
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
/// This is file I/O, so it lives in tools/ (core has no file access). Errors are Status values;
/// yaml-cpp exceptions never escape.
#pragma once

#include <cstddef>
#include <string>

#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::tools {

/// The file name Autoware looks for in a map directory.
inline constexpr const char* kProjectorInfoFileName = "map_projector_info.yaml";
/// Larger files are refused before parsing (the real file is a few hundred bytes).
inline constexpr std::size_t kMaxProjectorInfoFileBytes = 64 * 1024;

/// Parses the YAML text and validates it (core::ValidateProjectorInfo). Errors: INVALID_ARGUMENT.
Result<core::ProjectorInfo> ParseProjectorInfoYaml(const std::string& text);

/// Writes the keys the projector type uses, in Autoware's README order, with numbers in their
/// shortest exact decimal form (so ParseProjectorInfoYaml returns an equal ProjectorInfo).
/// map_origin.altitude is always written (Autoware's current loader ignores it; see docs/geo.md).
std::string ProjectorInfoToYaml(const core::ProjectorInfo& info);

/// Reads and parses a file. Errors: NOT_FOUND, INVALID_ARGUMENT (too large, bad content; the
/// message starts with the path), UNAVAILABLE (read failure).
Result<core::ProjectorInfo> ReadProjectorInfoFile(const std::string& path);
/// Reads `<map_dir>/map_projector_info.yaml`.
Result<core::ProjectorInfo> ReadProjectorInfoFromMapDir(const std::string& map_dir);
/// Writes ProjectorInfoToYaml(info) to `path` (through a temporary file and a rename). Invalid
/// info is refused (INVALID_ARGUMENT) so no unreadable file is produced. Errors: UNAVAILABLE.
Status WriteProjectorInfoFile(const std::string& path, const core::ProjectorInfo& info);

}  // namespace hdmap::tools
