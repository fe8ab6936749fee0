# Server tests: config, auth, the streaming log validator (unit), and the service end to end
# (integration: real server on 127.0.0.1:0, real embedded store in a temp dir, real client).
hdmap_add_test(server_unit_test
  SOURCES server_config_test.cpp auth_test.cpp log_stream_validator_test.cpp error_model_test.cpp
  DEPS hdmap::server hdmap::client hdmap::logio hdmap::codec hdmap::proto hdmap::error_details ZLIB::ZLIB
  LABELS unit)
target_include_directories(server_unit_test PRIVATE ${PROJECT_SOURCE_DIR}/server/src)

hdmap_add_test(server_integration_test
  SOURCES service_test.cpp auth_matrix_test.cpp tls_test.cpp health_test.cpp web_test.cpp
  DEPS hdmap::server hdmap::client hdmap::storage hdmap::logio hdmap::codec hdmap::proto_grpc ZLIB::ZLIB
       PkgConfig::HTTPLIB hdmap::digest nlohmann_json::nlohmann_json GDAL::GDAL
  LABELS integration)
target_include_directories(server_integration_test PRIVATE ${PROJECT_SOURCE_DIR}/server/src)

add_dependencies(server_integration_test hdmapctl)  # tls_test runs hdmapctl

hdmap_add_test(hdmapd_process_test
  SOURCES hdmapd_process_test.cpp
  DEPS hdmap::server hdmap::client hdmap::storage hdmap::logio hdmap::codec hdmap::proto nlohmann_json::nlohmann_json
       ZLIB::ZLIB PostgreSQL::PostgreSQL
  LABELS integration
  PROPERTIES FIXTURES_REQUIRED services)
target_compile_definitions(hdmapd_process_test PRIVATE HDMAP_TEST_PG_DIR="${HDMAP_TEST_PG_DIR}"
                                                       HDMAP_TEST_S3_DIR="${HDMAP_TEST_S3_DIR}")
add_dependencies(hdmapd_process_test hdmapd hdmapctl)

hdmap_add_test(sigkill_test
  SOURCES sigkill_test.cpp
  DEPS hdmap::server hdmap::client hdmap::storage hdmap::logio hdmap::codec hdmap::proto ZLIB::ZLIB
  LABELS integration)
add_dependencies(sigkill_test hdmapd)
