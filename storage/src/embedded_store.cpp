// OpenEmbeddedStore: the four SQLite-backed stores over one Engine.
#include "engine.hpp"
#include "hdmap/storage/stores.hpp"
#include "store_factories.hpp"

namespace hdmap::storage {

Result<Stores> OpenEmbeddedStore(const EmbeddedStoreConfig& config) {
  HDMAP_ASSIGN_OR_RETURN(std::shared_ptr<Engine> engine, Engine::Open(config));
  Stores s;
  s.tiles = NewSqliteTileStore(engine);
  s.logs = NewSqliteLogStore(engine);
  s.jobs = NewSqliteJobQueue(engine);
  s.reports = NewSqliteReportStore(engine);
  s.changes = engine->changes();
  s.metadata = engine->db().dialect() == sql::Dialect::kPostgres ? "postgres" : "sqlite";
  return s;
}

}  // namespace hdmap::storage
