/// @file projector_info.hpp
/// @brief `ProjectorInfo`: how a map frame is tied to WGS84, following Autoware's
/// `map_projector_info.yaml` (autoware_map_msgs/MapProjectorInfo) so Autoware maps fit.
///
/// A map stores points in a metric "map frame" (x east-ish, y north-ish, z up, metres). The
/// projector info says which projection produced that frame from WGS84 latitude/longitude:
///
/// - `LocalCartesian` (map_origin lat/lon/alt): GeographicLib's ENU frame at the origin.
/// - `LocalCartesianUTM` (map_origin lat/lon/alt): UTM in the origin's zone, minus the origin's UTM.
/// - `MGRS` (mgrs_grid, e.g. "54SUE"): UTM in the grid's zone, minus the 100 km square's SW corner.
/// - `TransverseMercator` (map_origin lat/lon, scale_factor): TM about the origin's meridian,
///   y minus the origin's northing.
/// - `Local` (nothing): not geo-referenced; no lat/lon conversion.
///
/// Heights: `vertical_datum` is the datum of the map frame's z (and of map_origin.altitude).
/// `WGS84` (default) means ellipsoidal heights; `EGM2008` means orthometric heights above the
/// EGM2008 geoid, which needs a geoid model (see map_projector.hpp). docs/geo.md has the details
/// and the places where hdmap deliberately differs from Autoware.
///
/// This header is plain data plus validation; it does no I/O (the YAML reader lives in tools/).
#pragma once

#include <string>
#include <string_view>

#include "hdmap/core/status.hpp"

namespace hdmap::core {

enum class ProjectorType {
  kLocal,               ///< "Local": no geo-reference
  kLocalCartesian,      ///< "LocalCartesian"
  kLocalCartesianUtm,   ///< "LocalCartesianUTM"
  kMgrs,                ///< "MGRS"
  kTransverseMercator,  ///< "TransverseMercator"
};

enum class VerticalDatum {
  kWgs84,    ///< "WGS84": z and altitudes are heights above the WGS84 ellipsoid (m)
  kEgm2008,  ///< "EGM2008": z and altitudes are heights above the EGM2008 geoid (m)
};

/// Autoware's default scale factor (UTM's k0); Autoware forces it for LocalCartesianUTM and MGRS.
inline constexpr double kUtmScaleFactor = 0.9996;

/// A WGS84 point used as map origin (Autoware's geographic_msgs/GeoPoint).
struct GeoOrigin {
  double latitude_deg = 0.0;   ///< [-90, 90], degrees, WGS84
  double longitude_deg = 0.0;  ///< [-180, 180], degrees, WGS84
  double altitude_m = 0.0;     ///< metres, in `vertical_datum`; optional in the YAML (default 0)

  bool operator==(const GeoOrigin&) const = default;
};

/// The contents of a map_projector_info.yaml. Fields a projector type does not use keep their
/// defaults (the YAML reader rejects them if they are present).
struct ProjectorInfo {
  ProjectorType projector_type = ProjectorType::kLocal;
  VerticalDatum vertical_datum = VerticalDatum::kWgs84;
  /// MGRS only: a 100 km grid square, zone + band + two letters ("54SUE"), case-insensitive.
  std::string mgrs_grid;
  /// LocalCartesian, LocalCartesianUTM, TransverseMercator only.
  GeoOrigin map_origin;
  /// TransverseMercator only: scale on the central meridian, > 0. Default 0.9996 as in Autoware.
  double scale_factor = kUtmScaleFactor;

  bool operator==(const ProjectorInfo&) const = default;
};

/// Autoware's spelling ("LocalCartesianUTM", "WGS84", ...).
std::string_view ProjectorTypeName(ProjectorType type);
std::string_view VerticalDatumName(VerticalDatum datum);
/// Exact (case-sensitive) Autoware names. Error: INVALID_ARGUMENT listing the valid names.
Result<ProjectorType> ParseProjectorType(std::string_view name);
Result<VerticalDatum> ParseVerticalDatum(std::string_view name);

/// Whether the type reads map_origin / mgrs_grid / scale_factor.
bool UsesMapOrigin(ProjectorType type);
bool UsesMgrsGrid(ProjectorType type);
bool UsesScaleFactor(ProjectorType type);

/// The scale factor the projection really uses: `scale_factor` for TransverseMercator, 0.9996
/// for LocalCartesianUTM and MGRS, 1.0 for Local and LocalCartesian (Autoware's
/// map_projection_loader overwrites the field the same way).
double EffectiveScaleFactor(const ProjectorInfo& info);

/// Checks the fields the type uses: finite origin with latitude in [-90, 90] and longitude in
/// [-180, 180], a UTM-covered origin latitude [-80, 84) for LocalCartesianUTM, a parsable
/// 100 km MGRS square in a UTM zone for MGRS, a finite scale_factor > 0 for TransverseMercator.
/// Error: INVALID_ARGUMENT naming the field (e.g. "map_origin.latitude").
Status ValidateProjectorInfo(const ProjectorInfo& info);

}  // namespace hdmap::core
