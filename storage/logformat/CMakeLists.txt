# hdmap_logformat: the drive-log byte framing alone (file header, chunk headers, CRCs, ScanChunks;
# docs/formats.md "Drive logs"), small enough for the client library to link. zlib provides
# crc32; libprotobuf-dev depends on zlib1g-dev, so it is always installed with it.
hdmap_add_library(hdmap_logformat
  SOURCES src/log_format.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS ZLIB::ZLIB)
