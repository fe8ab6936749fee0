/// @file geoid_file.hpp
/// @brief EGM2008 geoid heights from a GeographicLib geoid grid file (`.pgm`), as a
/// `core::GeoidModel` for maps with `vertical_datum: EGM2008`.
///
/// Debian 12 ships no geoid data (libgeographiclib-dev has the code, not the grids). Install a
/// grid with GeographicLib's `geographiclib-get-geoids egm2008-1` (or the smaller egm2008-2_5 /
/// egm2008-5; default directory /usr/share/GeographicLib/geoids or /usr/local/share/...), then
/// pass the path of the `.pgm` file. Geoid height N (m) is interpolated by GeographicLib::Geoid
/// (cubic by default); ellipsoidal height h = orthometric height H + N.
///
/// Reading files is why this is in tools/, not core. Errors are Status values; GeographicLib
/// exceptions never escape. The returned model is thread-safe (a mutex around GeographicLib's
/// single-cell cache, or no lock at all with load_into_memory).
#pragma once

#include <memory>
#include <string>

#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::tools {

struct GeoidFileOptions {
  /// GeographicLib's cubic interpolation (default, as GeographicLib); false: bilinear.
  bool cubic = true;
  /// Read the whole grid at load time (GeographicLib's thread-safe mode, lock-free lookups).
  /// Default false: egm2008-1.pgm is ~470 MB; lookups then read the file under a mutex.
  bool load_into_memory = false;
};

/// Loads an EGM2008 grid. The file must be a GeographicLib geoid PGM whose name starts with
/// "egm2008" or whose Description header mentions EGM2008 (so an EGM96 grid is not silently used
/// for an EGM2008 map). Errors: NOT_FOUND (no file), INVALID_ARGUMENT (not a .pgm path),
/// FAILED_PRECONDITION (not an EGM2008 grid), DATA_LOSS (not a valid geoid PGM).
Result<std::shared_ptr<const core::GeoidModel>> LoadEgm2008GeoidFile(const std::string& pgm_path,
                                                                     const GeoidFileOptions& options = {});

/// core::MapProjector::Create for a map, loading the geoid from `geoid_pgm_path` only when the
/// map's vertical_datum is EGM2008. With an empty path an EGM2008 map fails with the core's
/// FAILED_PRECONDITION message; with a path that does not load, with LoadEgm2008GeoidFile's error.
Result<core::MapProjector> CreateMapProjector(const core::ProjectorInfo& info, const std::string& geoid_pgm_path = "",
                                              const GeoidFileOptions& options = {});

}  // namespace hdmap::tools
