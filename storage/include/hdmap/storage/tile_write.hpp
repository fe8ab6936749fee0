/// @file tile_write.hpp
/// @brief A tile encoded for a commit: both profiles (codec kExact, the copy of record, and
/// kCompact, what clients fetch) under the map's id. The one place a TileWrite is made from a
/// tile (workers, the import RPC, store imports).
#pragma once

#include <optional>
#include <string>

#include "hdmap/core/tile/tile.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::storage {

/// Errors: the codec's (INVALID_ARGUMENT for a tile it cannot encode).
Result<TileWrite> EncodeTileWrite(const core::Tile& tile, const std::string& map_id,
                                  std::optional<uint64_t> base_version = std::nullopt);

}  // namespace hdmap::storage
