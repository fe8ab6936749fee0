# storage/: codecs and stores, one folder per target (docs/architecture.md):
#   codec/  hdmap_codec   tile <-> bytes; linked by the client, so no SQLite here
#   log/    hdmap_logio   drive-log reader/writer (protobuf messages as the on-disk format)
#   (this folder) hdmap_storage: the SQLite/file stores (the server issue)
# gRPC and PCL are never linked here.
foreach(sub codec log)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
