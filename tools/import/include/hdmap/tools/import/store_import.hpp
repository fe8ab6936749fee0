/// @file store_import.hpp
/// @brief A map directory straight into a store (no server): creates the map (its tile layout and
/// geo-referencing from map.yaml / map_projector_info.yaml) and commits every tile in one job,
/// as ImportBaseMap does through hdmapd. For benchmarks, tests and offline tools.
#pragma once

#include <string>

#include "hdmap/core/status.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::tools {

struct StoreImportOptions {
  std::string map_id;      ///< "" = the directory's map id
  std::string import_id;   ///< the commit's job id; "" = "import-<map id>-base"
  storage::ReviewPolicy review_policy = storage::ReviewPolicy::kAutoMerge;
  uint32_t confirmations_k = 1;
};

/// Returns the map version of the import. Errors: the map directory's (NOT_FOUND, DATA_LOSS),
/// the store's (ALREADY_EXISTS: the map exists).
Result<uint64_t> ImportMapDirIntoStore(const std::string& map_dir, const storage::Stores& stores,
                                       const StoreImportOptions& options = {});

/// A drive-log file into the store's log store as a committed upload (one chunk: for tests and
/// benchmarks; vehicles upload through hdmapd). The whole file is read into memory. Returns the
/// upload info (its log id is `log_id`). Errors: NOT_FOUND (file), the log store's.
Result<storage::UploadInfo> PutLogIntoStore(const storage::Stores& stores, const std::string& path,
                                            const std::string& log_id, const std::string& vehicle_id,
                                            const std::string& map_id);

}  // namespace hdmap::tools
