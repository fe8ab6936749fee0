/// @file tile_cells.hpp
/// @brief Cell algebra on tiles, used to hold evidence aside, apply change regions and revert
/// jobs: the NDT voxels that contain a set of evidence cells, moving those voxels' statistics
/// out of a tile, merging tiles into a keyed set, and undoing one version's contribution.
/// Pure functions over core::Tile (no store); thread-compatible.
#pragma once

#include <map>
#include <optional>
#include <set>
#include <vector>

#include "hdmap/core/geometry/voxel_key.hpp"
#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::core {

/// Voxel keys in VoxelKeyLess order.
using VoxelKeySet = std::set<VoxelKey, bool (*)(const VoxelKey&, const VoxelKey&)>;
inline VoxelKeySet MakeVoxelKeySet() { return VoxelKeySet(&VoxelKeyLess); }

/// Per NDT layer (resolutions `layers`, m), the keys of the voxels that contain the centre of
/// any of `cells` (keys at `evidence_res`).
std::vector<VoxelKeySet> NdtKeysOfCells(const std::vector<VoxelKey>& cells, double evidence_res,
                                        const std::vector<double>& layers);

/// Moves the statistics of `tile`'s own NDT voxels listed in `keys` (per layer) out of `tile`
/// into `*taken` (created with the tile's key and config on first use; `taken` may be null to
/// drop them). Returns whether anything moved. Errors: the tile's (inconsistent statistics).
Result<bool> TakeCells(Tile* tile, const std::vector<VoxelKeySet>& keys, std::optional<Tile>* taken);

/// (*tiles)[key] += tile; moved in when the key is new.
Status MergeTileInto(const TileKey& key, Tile tile, std::map<TileKey, Tile>* tiles);

/// `latest` with the contribution of one version undone: latest + before − after, where
/// `before`/`after` are the tile just before and at that version. Statistics and evidence counts
/// come out exact (moments to rounding). Errors: FAILED_PRECONDITION when `latest` no longer
/// holds what that version added (a later version removed part of it).
Result<Tile> WithoutContribution(const Tile& latest, const Tile& before, const Tile& after);

/// No NDT cells in any layer, no evidence, no provenance.
bool IsEmptyTile(const Tile& t);

}  // namespace hdmap::core
