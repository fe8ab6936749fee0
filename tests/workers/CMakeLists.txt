# The pipeline end to end: simulator logs, a base map built like `hdmapctl map build`, a real
# embedded store (docs/workers.md).
hdmap_add_test(pipeline_test
  SOURCES pipeline_test.cpp
  DEPS hdmap::workers hdmap::sim hdmap::import hdmap::codec
  LABELS integration)

# hdmapd's in-process worker and hdmap-worker processes through the real server and client, on
# SQLite and on PostgreSQL + S3 (two replicas, two workers).
hdmap_add_test(worker_service_test
  SOURCES worker_service_test.cpp
  DEPS hdmap::server hdmap::client hdmap::sim hdmap::import hdmap::codec hdmap::proto PostgreSQL::PostgreSQL
  LABELS integration
  PROPERTIES FIXTURES_REQUIRED services)
target_compile_definitions(worker_service_test PRIVATE HDMAP_WORKER_BINARY="$<TARGET_FILE:hdmap-worker>"
                                                       HDMAP_TEST_PG_DIR="${HDMAP_TEST_PG_DIR}"
                                                       HDMAP_TEST_S3_DIR="${HDMAP_TEST_S3_DIR}")
add_dependencies(worker_service_test hdmap-worker hdmapd)

# The persisted change-region payload: round trip, golden file, damaged bytes.
hdmap_add_test(region_payload_test
  SOURCES region_payload_test.cpp
  DEPS hdmap::workers hdmap::codec
  LABELS unit)

# Map truth on a real KITTI city drive with injected changes (../shared/data/real; skipped
# without it): full rate and keyframes, poses without GNSS.
hdmap_add_test(real_drive_test
  SOURCES real_drive_test.cpp
  DEPS hdmap::workers hdmap::sim hdmap::import hdmap::codec
  LABELS integration)
