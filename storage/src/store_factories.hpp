// Constructors of the SQLite-backed stores over one Engine (internal to hdmap_storage).
#pragma once

#include <memory>

#include "engine.hpp"
#include "hdmap/storage/stores.hpp"

namespace hdmap::storage {

std::shared_ptr<TileStore> NewSqliteTileStore(std::shared_ptr<Engine> engine);
std::shared_ptr<LogStore> NewSqliteLogStore(std::shared_ptr<Engine> engine);
std::shared_ptr<JobQueue> NewSqliteJobQueue(std::shared_ptr<Engine> engine);
std::shared_ptr<ReportStore> NewSqliteReportStore(std::shared_ptr<Engine> engine);

}  // namespace hdmap::storage
