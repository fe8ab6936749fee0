# Tests: one folder per area, each with its own CMakeLists.txt (so areas evolve independently).
# Labels: unit (fast, hermetic), integration (real servers on 127.0.0.1), e2e.

# The PostgreSQL server of the tests: a throw-away cluster (tools/pg-test.sh) started once per
# ctest run as the fixture "postgres" and stopped after the last test that requires it. Its
# directory is in /tmp (the server runs as the postgres user, which must reach it); tests find
# its URL in HDMAP_TEST_PG_DIR/url (tests/testing/pg_database.hpp).
string(MD5 HDMAP_BUILD_HASH "${PROJECT_BINARY_DIR}")
string(SUBSTRING "${HDMAP_BUILD_HASH}" 0 12 HDMAP_BUILD_HASH)
set(HDMAP_TEST_PG_DIR "/tmp/hdmap-pg-${HDMAP_BUILD_HASH}")
add_test(NAME postgres_start COMMAND ${PROJECT_SOURCE_DIR}/tools/pg-test.sh start ${HDMAP_TEST_PG_DIR})
add_test(NAME postgres_stop COMMAND ${PROJECT_SOURCE_DIR}/tools/pg-test.sh stop ${HDMAP_TEST_PG_DIR})
set_tests_properties(postgres_start PROPERTIES FIXTURES_SETUP "postgres;services" LABELS "unit")
set_tests_properties(postgres_stop PROPERTIES FIXTURES_CLEANUP "postgres;services" LABELS "unit")
# The S3 server of the tests: OpenStack Swift with s3api (tools/s3-test.sh), the fixture "s3";
# endpoint and credentials in HDMAP_TEST_S3_DIR/{endpoint,access_key,secret_key}.
set(HDMAP_TEST_S3_DIR "/tmp/hdmap-s3-${HDMAP_BUILD_HASH}")
add_test(NAME s3_start COMMAND ${PROJECT_SOURCE_DIR}/tools/s3-test.sh start ${HDMAP_TEST_S3_DIR})
add_test(NAME s3_stop COMMAND ${PROJECT_SOURCE_DIR}/tools/s3-test.sh stop ${HDMAP_TEST_S3_DIR})
set_tests_properties(s3_start PROPERTIES FIXTURES_SETUP "s3;services" LABELS "unit")
set_tests_properties(s3_stop PROPERTIES FIXTURES_CLEANUP "s3;services" LABELS "unit")
# Tests that need both require the fixture "services" (one word: a list would not survive
# gtest_discover_tests' PROPERTIES).
foreach(area smoke layering core geo codec storage server client tools import workers fuzz e2e web)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${area}/CMakeLists.txt)
    add_subdirectory(${area})
  endif()
endforeach()
