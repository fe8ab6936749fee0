# hdmap_geo: map frames and geo-referencing (Autoware map_projector_info conventions) on GeographicLib.
# Core rules apply (docs/architecture.md): no files; the YAML reader and the geoid-file loader are in
# tools/common (hdmap_mapmeta).
hdmap_add_library(hdmap_geo
  SOURCES
    src/projector_info.cpp
    src/map_projector.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS GeographicLib::GeographicLib)
