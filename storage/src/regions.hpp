// Change reports and regions in SQLite: validation, the write done inside CommitJob, and row
// decoding shared with the ReportStore (internal to hdmap_storage).
#pragma once

#include <cstdint>
#include <string>

#include "hdmap/storage/stores.hpp"
#include "sqlite.hpp"

namespace hdmap::storage {

/// Checks a report about to be committed with job `job_id` on map `map_id` (ids, enums, finite
/// numbers, ranges). INVALID_ARGUMENT naming the field.
Status ValidateReport(const ChangeReport& report, const std::string& map_id, const std::string& job_id);

/// Inside CommitJob's transaction: inserts the report, its region snapshots, and upserts the
/// latest state of each region (keeping the stored review fields). Fills empty report/region
/// ids as documented in stores.hpp.
/// Each region written gets revision = `map_version`. With a `guard`, a region the report names
/// whose stored revision is newer than guard->read_at_map_version is ABORTED.
Status WriteReport(sql::Connection& c, ChangeReport report, const std::string& map_id, const std::string& job_id,
                   uint64_t map_version, int64_t now_ns, const RegionGuard* guard);

/// Inside CommitJob's transaction: ABORTED when a region of `map_id` whose x/y box meets the
/// guard's was written after guard.read_at_map_version.
Status CheckRegionGuard(sql::Connection& c, const std::string& map_id, const RegionGuard& guard);

/// The region columns in table order, as a SELECT list ("region_id, type, ...").
extern const char* const kRegionColumns;
/// The latest-state columns after kRegionColumns in `regions` (held_evidence, revision).
extern const char* const kRegionStateColumns;
inline constexpr int kRegionColumnCount = 22;
/// Decodes kRegionColumns starting at column `first` (map_id, held_evidence and revision are not
/// set).
Result<ChangeRegion> ReadRegionColumns(const sql::Stmt& s, int first);

}  // namespace hdmap::storage
