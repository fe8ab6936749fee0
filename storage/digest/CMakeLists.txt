# hdmap_digest: SHA-256 in hex (OpenSSL), shared by storage, server and client.
hdmap_add_library(hdmap_digest
  SOURCES src/sha256.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS OpenSSL::Crypto)
