/// @file map_projector.hpp
/// @brief `MapProjector`: WGS84 (latitude, longitude, ellipsoidal height) ⇄ map frame (x, y, z),
/// for every Autoware projector type (see projector_info.hpp), with GeographicLib underneath.
///
/// Frames and units:
/// - Geodetic side: WGS84 latitude and longitude in degrees, height in metres above the WGS84
///   *ellipsoid* (what a GNSS/INS reports), whatever the map's vertical datum.
/// - Map side: metres. x points east and y north at the origin (grid east/north for the
///   UTM/TM/MGRS frames), z up. For LocalCartesian the frame is GeographicLib's exact ENU frame
///   at the origin (rigid, z along the origin's ellipsoid normal). For LocalCartesianUTM, MGRS and
///   TransverseMercator, (x, y) are projected grid coordinates (scaled by the grid scale, see
///   GridScale) and z = height in the map's vertical datum − map_origin.altitude (MGRS: − 0), as in
///   Autoware's autoware_geography_utils::project_forward.
///
/// Valid zones (outside → INVALID_ARGUMENT naming the field):
/// - LocalCartesianUTM, MGRS: the UTM zone of the origin / grid square, with GeographicLib's
///   extended UTM limits (easting 0–1000 km, i.e. ±500 km from the central meridian; northing
///   −9100–9600 km in a northern-hemisphere frame, 900–19600 km in a southern one). Points in
///   the other hemisphere are carried over as GeographicLib's UTMUPS::Transfer does.
/// - TransverseMercator: within 60° of longitude of the central meridian and |x|/k0 ≤ 500 km.
/// - LocalCartesian: within kMaxLocalCartesianRangeM (3-D distance) of the origin.
///
/// Heights: with `vertical_datum: EGM2008` a GeoidModel must be supplied (Debian ships no geoid
/// grid; tools/common's LoadGeoidFile reads a GeographicLib .pgm). Without one, Create fails
/// with FAILED_PRECONDITION and a message saying what to install.
///
/// Thread-safety: a MapProjector is immutable after Create and cheap to copy (shared state);
/// all const methods may be called concurrently. Results are deterministic.
///
/// @code
///   ProjectorInfo info;
///   info.projector_type = ProjectorType::kLocalCartesianUtm;
///   info.map_origin = {35.6762, 139.6503, 0.0};
///   HDMAP_ASSIGN_OR_RETURN(MapProjector proj, MapProjector::Create(info));
///   HDMAP_ASSIGN_OR_RETURN(Vec3 p_map, proj.Forward(35.68, 139.66, 40.0));
///   HDMAP_ASSIGN_OR_RETURN(double gamma, proj.GridConvergenceRad(35.68, 139.66));
///   const double yaw_map = yaw_enu + gamma;  // INS heading (ENU, ccw from east) into the map
/// @endcode
#pragma once

#include <memory>
#include <string>
#include <utility>

#include "hdmap/core/geo/projector_info.hpp"
#include "hdmap/core/geometry/pose.hpp"
#include "hdmap/core/status.hpp"

namespace hdmap::core {

/// Beyond this 3-D distance (m) from the origin a LocalCartesian frame is refused: a map that
/// large belongs in a UTM-based frame.
inline constexpr double kMaxLocalCartesianRangeM = 500e3;

/// A WGS84 position.
struct Geodetic {
  double lat_deg = 0.0;   ///< latitude, degrees
  double lon_deg = 0.0;   ///< longitude, degrees, in [-180, 180]
  double height_m = 0.0;  ///< height above the WGS84 ellipsoid, metres

  bool operator==(const Geodetic&) const = default;
};

/// Geoid undulation source for `vertical_datum: EGM2008` (implemented in tools/, which may read
/// files). Implementations must be thread-safe.
class GeoidModel {
 public:
  virtual ~GeoidModel() = default;
  /// N (m): height of the geoid above the WGS84 ellipsoid at (lat, lon), so that
  /// ellipsoidal height h = orthometric height H + N.
  virtual Result<double> GeoidHeightM(double lat_deg, double lon_deg) const = 0;
  /// Human-readable identity for messages, e.g. "egm2008-1 (/usr/share/GeographicLib/geoids)".
  virtual std::string Description() const = 0;
};

class MapProjector {
 public:
  /// Builds a projector. Errors: INVALID_ARGUMENT (ValidateProjectorInfo), FAILED_PRECONDITION
  /// (projector_type Local, which has no geo-reference; EGM2008 without a geoid model).
  /// `geoid` is used only for EGM2008 and may be null otherwise.
  static Result<MapProjector> Create(const ProjectorInfo& info, std::shared_ptr<const GeoidModel> geoid = nullptr);

  const ProjectorInfo& info() const;
  /// One line for logs, e.g. "LocalCartesianUTM, UTM zone 54N, origin (35.6762, 139.6503, 0), WGS84".
  std::string Describe() const;

  /// WGS84 → map frame (m). Errors: INVALID_ARGUMENT for non-finite input, latitude outside
  /// [-90, 90], longitude outside [-180, 180], or a point outside the valid zone.
  Result<Vec3> Forward(double lat_deg, double lon_deg, double height_m) const;
  Result<Vec3> Forward(const Geodetic& geodetic) const;

  /// Map frame (m) → WGS84. Errors: INVALID_ARGUMENT for non-finite input or a point outside
  /// the valid zone (the message names map_xyz.x / .y / .z).
  Result<Geodetic> Reverse(const Vec3& map_xyz) const;

  /// Meridian convergence γ (rad) at a WGS84 position: the angle from true north to the map's
  /// +y direction, measured clockwise (GeographicLib's convention). A heading given as ENU yaw
  /// (rad, counter-clockwise from east) becomes map yaw = enu_yaw + γ. Zero at the origin of a
  /// LocalCartesian frame and on the central meridian of the UTM/TM frames. Errors as Forward.
  Result<double> GridConvergenceRad(double lat_deg, double lon_deg) const;

  /// Point scale k of the map frame at a WGS84 position: horizontal map distance / distance on
  /// the ellipsoid. 1 for LocalCartesian (a rigid frame); 0.9996 on a UTM central meridian,
  /// about 1.0004 at 250 km from it. Errors as Forward.
  Result<double> GridScale(double lat_deg, double lon_deg) const;

  /// R_map_enu: rotates vectors in the local ENU frame at (lat, lon) into the map frame, so an
  /// INS attitude R_enu_body gives R_map_body = R_map_enu · R_enu_body. Exact (GeographicLib's
  /// LocalCartesian matrix) for LocalCartesian; Rz(γ) for the projected frames (conformal in
  /// x/y, z vertical). Errors as Forward.
  Result<Mat3> RotationMapFromEnu(double lat_deg, double lon_deg) const;

 private:
  struct Impl;  // defined in map_projector.cpp (GeographicLib stays out of this header)
  explicit MapProjector(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

}  // namespace hdmap::core
