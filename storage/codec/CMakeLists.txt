# hdmap_codec: tile <-> bytes (exact and compact profiles). Linked by the client: no SQLite here.
hdmap_add_library(hdmap_codec
  SOURCES src/tile_codec.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS draco::draco PkgConfig::XXHASH ZLIB::ZLIB)
