// The embedded store's SQLite schema and its migrations (internal; documented in docs/storage.md).
#pragma once

#include "hdmap/core/status.hpp"
#include "sql.hpp"

namespace hdmap::storage {

/// "HDMP": PRAGMA application_id of every hdmap database.
inline constexpr int32_t kApplicationId = 0x48444d50;

/// Brings the database to the current schema version, applying each missing migration in order,
/// each in its own BEGIN IMMEDIATE transaction together with its schema_version row (so two
/// processes opening the same store at once migrate it once). `*from_version` is the version
/// found. Errors: FAILED_PRECONDITION (schema newer than this binary, or not an hdmap database),
/// DATA_LOSS (corrupt), UNAVAILABLE (busy).
Status MigrateSchema(sql::Connection& c, int64_t now_ns, int* from_version);

/// Version of the PostgreSQL schema this binary writes (its own numbering; schema.cpp lists it).
inline constexpr int kPostgresSchemaVersion = 2;

/// The same for PostgreSQL: every missing migration in one transaction under an advisory lock
/// (so any number of processes starting at once migrate it once).
Status MigratePostgresSchema(sql::Connection& c, int64_t now_ns, int* from_version);

}  // namespace hdmap::storage
