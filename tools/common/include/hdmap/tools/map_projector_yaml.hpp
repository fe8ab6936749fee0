/// @file map_projector_yaml.hpp
/// @brief Autoware's `map_projector_info.yaml` (the file beside `pointcloud_map.pcd` in an
/// Autoware map directory) read from and written to files. The text codec, its accepted keys and
/// its strictness are hdmap/storage/projector_yaml.hpp's, which the server shares; this header
/// re-exports its two functions under hdmap::tools and adds the file access (tools/, because
/// core has none).
#pragma once

#include <cstddef>
#include <string>

#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/storage/projector_yaml.hpp"

namespace hdmap::tools {

/// The file name Autoware looks for in a map directory.
inline constexpr const char* kProjectorInfoFileName = "map_projector_info.yaml";
/// Larger files are refused before parsing (the real file is a few hundred bytes).
inline constexpr std::size_t kMaxProjectorInfoFileBytes = 64 * 1024;

using storage::ParseProjectorInfoYaml;
using storage::ProjectorInfoToYaml;

/// Reads and parses a file. Errors: NOT_FOUND, INVALID_ARGUMENT (too large, bad content; the
/// message starts with the path), UNAVAILABLE (read failure).
Result<core::ProjectorInfo> ReadProjectorInfoFile(const std::string& path);
/// Reads `<map_dir>/map_projector_info.yaml`.
Result<core::ProjectorInfo> ReadProjectorInfoFromMapDir(const std::string& map_dir);
/// Writes ProjectorInfoToYaml(info) to `path` (through a temporary file and a rename). Invalid
/// info is refused (INVALID_ARGUMENT) so no unreadable file is produced. Errors: UNAVAILABLE.
Status WriteProjectorInfoFile(const std::string& path, const core::ProjectorInfo& info);

}  // namespace hdmap::tools
