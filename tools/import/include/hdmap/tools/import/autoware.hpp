/// @file autoware.hpp
/// @brief Autoware point cloud maps ⇄ hdmap map directories (`hdmapctl import autoware`,
/// `hdmapctl map export --autoware`).
///
/// An Autoware map folder (autoware_map_loader's conventions):
/// @code
///   MAP/map_projector_info.yaml       the map frame (map_projector_yaml.hpp)
///   MAP/pointcloud_map_metadata.yaml  x_resolution, y_resolution, and per file [min_x, min_y]
///   MAP/pointcloud_map.pcd/*.pcd      the tiles (or MAP/pointcloud_map/*.pcd; or a single
///                                     MAP/pointcloud_map.pcd file without metadata)
/// @endcode
/// `pointcloud_map_metadata.yaml`: `x_resolution: 20.0`, `y_resolution: 20.0`, then one entry
/// per PCD file name, `A.pcd: [1200, 2500]`, meaning the file covers min_x ≤ x < min_x +
/// x_resolution, min_y ≤ y < min_y + y_resolution (map frame, metres). Autoware's loader reads the
/// two bounds as integers and matches entries to files by file name; this reader also accepts
/// decimal bounds and looks for the metadata in MAP, MAP/pointcloud_map.pcd/ and
/// MAP/pointcloud_map/.
///
/// **Import**: every listed PCD is read (PCL, through cloud_io), its points (map frame) inserted
/// into NDT tiles of the requested config (provenance = job id), with at most
/// `max_resident_tiles` tiles in memory; the projector info is carried over. Points outside their
/// file's declared cell are still inserted and counted. PCD files present but not listed are
/// skipped and counted.
///
/// **Export**: per map tile with cells, one binary PCD `<ix>_<iy>.pcd` in OUT/pointcloud_map.pcd/,
/// the metadata with x_resolution = y_resolution = tile size and integer bounds (so the tile size
/// must be a whole number of metres), and map_projector_info.yaml. The points of one NDT layer:
///  - `sigma` (default): per cell with count ≥ min_count, the 8 points μ + Σᵢ ±sqrt(7/8 · λᵢ) · eᵢ
///    (λᵢ, eᵢ: eigen-decomposition of the cell's sample covariance; all sign combinations): their
///    mean is μ and their unbiased sample covariance is exactly the cell's, so an NDT built from
///    the exported points at the same resolution recovers the cells, and Autoware's NDT (at 6
///    points per voxel minimum) sees 8 points per cell. A point can still leave its voxel when a
///    cell's points hug one of its faces (the round-trip test measures how often). Fields x y z.
///  - `mean`: one point per cell at μ, with fields x y z count cov_xx cov_xy cov_xz cov_yy cov_yz
///    cov_zz (float32 / uint32) for viewing.
/// PCD coordinates are float32 (Autoware's format): 8 mm resolution at 100 km from the origin.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::tools {

inline constexpr const char* kAutowareMetadataFileName = "pointcloud_map_metadata.yaml";
inline constexpr const char* kAutowarePcdDirName = "pointcloud_map.pcd";

struct AutowareCell {
  std::string file;  ///< PCD file name (no directory)
  double min_x = 0.0, min_y = 0.0;
};
struct AutowareMetadata {
  double x_resolution = 0.0, y_resolution = 0.0;  ///< cell size (m), > 0
  std::vector<AutowareCell> cells;                ///< sorted by file name
};

/// Parses pointcloud_map_metadata.yaml. INVALID_ARGUMENT naming the key (missing or non-positive
/// resolutions, an entry that is not [min_x, min_y], a file name with a '/', a duplicate).
Result<AutowareMetadata> ParseAutowareMetadata(const std::string& text);
/// The YAML text (resolutions first, then entries in order; integral bounds written as integers).
std::string AutowareMetadataToYaml(const AutowareMetadata& metadata);

struct AutowareImportOptions {
  std::string map_id;               ///< "" = the folder name
  std::string job_id = "autoware";  ///< provenance of every point
  core::TileConfig tiles;           ///< 64 m tiles, NDT layers 2 m and 1 m, evidence 0.5 m
  double voxel_m = 0.0;             ///< downsample each PCD before insertion (0 = every point)
  size_t max_resident_tiles = 64;
  bool overwrite = false;
  bool sync = true;
};

struct AutowareImportSummary {
  std::string metadata_path;  ///< "" for a single-file map
  std::string pcd_dir;
  uint64_t files = 0, points = 0, points_inserted = 0;
  uint64_t points_outside_cells = 0;  ///< points outside their file's declared cell (still inserted)
  uint64_t unlisted_files = 0;        ///< PCD files not in the metadata (skipped)
  size_t tiles = 0;
  std::vector<uint64_t> cells_per_layer;
  size_t peak_resident_tiles = 0;
  double seconds = 0.0;
};

/// Imports the Autoware map folder `autoware_dir` into the map directory `out_map_dir`. Errors:
/// NOT_FOUND (no map_projector_info.yaml, no metadata and no single pointcloud_map.pcd, a listed
/// PCD missing), INVALID_ARGUMENT / DATA_LOSS for bad metadata or PCDs (naming the file),
/// ALREADY_EXISTS (out_map_dir holds a map and !overwrite).
Result<AutowareImportSummary> ImportAutowareMap(const std::string& autoware_dir, const std::string& out_map_dir,
                                                const AutowareImportOptions& options);

enum class AutowareExportPoints { kSigma, kMean };

struct AutowareExportOptions {
  int layer = -1;  ///< NDT layer index; -1 = the finest
  AutowareExportPoints points = AutowareExportPoints::kSigma;
  uint32_t min_count = 6;  ///< cells with fewer points are left out (PCL/Autoware NDT's minimum), ≥ 2
  bool overwrite = false;  ///< replace an existing export (its *.pcd files and metadata)
  bool sync = true;
};

struct AutowareExportSummary {
  std::string pcd_dir, metadata_path, projector_path;
  double resolution_m = 0.0;  ///< of the exported layer
  uint64_t files = 0, cells = 0, points = 0;
  uint64_t cells_skipped = 0;  ///< count below min_count
};

/// Exports the map directory `map_dir` as an Autoware tiled PCD map in `out_dir`. Errors:
/// MapDir::Open's, INVALID_ARGUMENT (no such layer, min_count < 2, a tile size that is not a
/// whole number of metres), ALREADY_EXISTS (out_dir holds a metadata file and !overwrite).
Result<AutowareExportSummary> ExportAutowareMap(const std::string& map_dir, const std::string& out_dir,
                                                const AutowareExportOptions& options);

}  // namespace hdmap::tools
