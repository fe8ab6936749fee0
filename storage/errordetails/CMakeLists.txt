# hdmap_error_details: an error's machine-readable detail <-> the google.rpc.Status bytes gRPC
# carries (server encodes, client and the HTTP adapter decode).
hdmap_add_library(hdmap_error_details
  SOURCES src/error_details.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS hdmap::proto)
