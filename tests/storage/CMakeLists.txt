# logio_test: the drive-log format (storage/log, hdmap::logio). zlib is linked directly because the
# tests re-encode the documented layout independently of the library.
hdmap_add_test(logio_test
  SOURCES log_io_test.cpp lidar_points_test.cpp log_validation_test.cpp log_golden_test.cpp frame_motion_test.cpp
  DEPS hdmap::logio ZLIB::ZLIB
  LABELS unit)

# store_test: the stores (storage/, hdmap::storage) on real SQLite files and a real PostgreSQL
# server (the ctest fixture "postgres") and a real S3 server (Swift, the fixture "s3"), real codec
# blobs in temp dirs. crash_test forks and execs store_crash_child and SIGKILLs it; the raw SQLite
# and OpenSSL links are the tests' own independent access (schema fixtures, SHA-256 of uploads).
hdmap_add_executable(store_crash_child
  SOURCES store_crash_child.cpp
  DEPS hdmap::storage hdmap::codec OpenSSL::Crypto)
hdmap_add_test(store_test
  SOURCES tile_store_test.cpp report_store_test.cpp job_queue_test.cpp log_store_test.cpp
          durability_test.cpp schema_test.cpp crash_test.cpp s3_blob_test.cpp copy_store_test.cpp
          pg_outage_test.cpp
  DEPS hdmap::storage hdmap::codec SQLite::SQLite3 PostgreSQL::PostgreSQL CURL::libcurl OpenSSL::Crypto
  LABELS unit
  PROPERTIES FIXTURES_REQUIRED services)
target_compile_definitions(store_test PRIVATE HDMAP_STORE_CRASH_CHILD="$<TARGET_FILE:store_crash_child>"
                                              HDMAP_TEST_PG_DIR="${HDMAP_TEST_PG_DIR}"
                                              HDMAP_TEST_S3_DIR="${HDMAP_TEST_S3_DIR}")
# s3_blob_test reads the bucket through the store's own S3 client (storage/src/s3.hpp).
target_include_directories(store_test PRIVATE ${PROJECT_SOURCE_DIR}/storage/src)
add_dependencies(store_test store_crash_child)
# store_measure: timings of the embedded store on the local disk (not a test; docs/storage.md).
hdmap_add_executable(store_measure
  SOURCES store_measure.cpp
  DEPS hdmap::storage hdmap::codec OpenSSL::Crypto Threads::Threads)

# The error model on the wire: ErrorDetail <-> google.rpc.Status bytes, decoded defensively.
hdmap_add_test(error_details_test
  SOURCES error_details_test.cpp
  DEPS hdmap::error_details hdmap::proto
  LABELS unit)
