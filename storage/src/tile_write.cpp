#include "hdmap/storage/tile_write.hpp"

#include "hdmap/codec/tile_codec.hpp"

namespace hdmap::storage {

Result<TileWrite> EncodeTileWrite(const core::Tile& tile, const std::string& map_id,
                                  std::optional<uint64_t> base_version) {
  TileWrite w;
  w.key = tile.key();
  w.base_version = base_version;
  codec::EncodeOptions eo;
  eo.map_id = map_id;
  eo.profile = codec::Profile::kExact;
  HDMAP_ASSIGN_OR_RETURN(w.exact_blob, codec::EncodeTile(tile, eo));
  eo.profile = codec::Profile::kCompact;
  HDMAP_ASSIGN_OR_RETURN(w.compact_blob, codec::EncodeTile(tile, eo));
  return w;
}

}  // namespace hdmap::storage
