#include "hdmap/tools/import/store_import.hpp"

#include "hdmap/digest/sha256.hpp"

#include <fstream>
#include <sstream>

#include "hdmap/storage/tile_write.hpp"
#include "hdmap/tools/import/map_dir.hpp"
#include "hdmap/tools/map_projector_yaml.hpp"

namespace hdmap::tools {

Result<uint64_t> ImportMapDirIntoStore(const std::string& map_dir, const storage::Stores& stores,
                                       const StoreImportOptions& options) {
  HDMAP_ASSIGN_OR_RETURN(MapDir dir, MapDir::Open(map_dir));
  storage::MapInfo mi;
  mi.map_id = options.map_id.empty() ? dir.info().map_id : options.map_id;
  mi.projector_yaml = ProjectorInfoToYaml(dir.info().projector);
  mi.tile_config = dir.info().tiles;
  mi.review_policy = options.review_policy;
  mi.confirmations_k = options.confirmations_k;
  HDMAP_RETURN_IF_ERROR(stores.tiles->CreateMap(mi));
  storage::JobCommit commit;
  commit.map_id = mi.map_id;
  commit.job_id = options.import_id.empty() ? "import-" + mi.map_id + "-base" : options.import_id;
  for (const auto& e : dir.tiles()) {
    HDMAP_ASSIGN_OR_RETURN(core::Tile t, dir.LoadTile(e.key));
    HDMAP_ASSIGN_OR_RETURN(storage::TileWrite w, storage::EncodeTileWrite(t, mi.map_id));
    w.key = e.key;
    commit.tiles.push_back(std::move(w));
  }
  return stores.tiles->CommitJob(commit);
}

Result<storage::UploadInfo> PutLogIntoStore(const storage::Stores& stores, const std::string& path,
                                            const std::string& log_id, const std::string& vehicle_id,
                                            const std::string& map_id) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound("cannot read " + path);
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string bytes = ss.str();
  storage::UploadRequest r;
  r.sha256_hex = digest::Sha256Hex(bytes);
  r.log_id = log_id;
  r.vehicle_id = vehicle_id;
  r.map_id = map_id;
  r.size_bytes = bytes.size();
  HDMAP_ASSIGN_OR_RETURN(storage::UploadInfo u, stores.logs->BeginUpload(r));
  HDMAP_RETURN_IF_ERROR(stores.logs->AppendChunk(u.upload_id, 0, bytes).status());
  return stores.logs->CommitUpload(u.upload_id);
}

}  // namespace hdmap::tools
