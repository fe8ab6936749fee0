# storage/: codecs and stores, one folder per target (docs/architecture.md):
#   codec/  hdmap_codec   tile <-> bytes; linked by the client, so no SQLite here
#   logformat/ hdmap_logformat  drive-log byte framing: headers, CRCs, chunk scanning (storage, client)
#   log/    hdmap_logio   drive-log reader/writer (protobuf messages as the on-disk format)
#   projector/ hdmap_projector_yaml  map_projector_info.yaml text <-> ProjectorInfo (server and tools)
#   digest/ hdmap_digest  SHA-256 hex (storage, server, client)
#   errordetails/ hdmap_error_details  Status detail <-> google.rpc.Status bytes (server, client)
#   (this folder) hdmap_storage: the SQLite/file stores (the server issue)
# gRPC and PCL are never linked here.
foreach(sub codec logformat log projector digest errordetails)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()

# hdmap_storage: the storage interfaces (stores.hpp): metadata in SQLite (WAL, the embedded
# default) or PostgreSQL (libpq), content-addressed tile blobs as files or S3 objects (libcurl,
# SigV4), durable resumable uploads (docs/storage.md).
hdmap_add_library(hdmap_storage
  SOURCES
    src/posix_file_system.cpp
    src/sqlite.cpp
    src/postgres.cpp
    src/s3.cpp
    src/schema.cpp
    src/tile_write.cpp
    src/engine.cpp
    src/regions.cpp
    src/tile_store.cpp
    src/log_store.cpp
    src/job_queue.cpp
    src/report_store.cpp
    src/embedded_store.cpp
    src/copy_store.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS hdmap::codec hdmap::digest SQLite::SQLite3 PostgreSQL::PostgreSQL CURL::libcurl Threads::Threads)
