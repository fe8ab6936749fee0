# hdmap_cloud_io: PCD/PLY/.bin reading for the CLI, benchmarks and tests (PCL lives here, not in core).
hdmap_add_library(hdmap_cloud_io
  SOURCES src/cloud_io.cpp
  PUBLIC_DEPS hdmap::core
  PRIVATE_DEPS hdmap::pcl)

# hdmap_mapmeta: map metadata files: map_projector_info.yaml (the text codec is storage's
# hdmap_projector_yaml) and EGM2008 geoid grids
# (GeographicLib::Geoid reads .pgm files), on top of hdmap_geo. File I/O, hence here and not in core.
hdmap_add_library(hdmap_mapmeta
  SOURCES
    src/map_projector_yaml.cpp
    src/geoid_file.cpp
  PUBLIC_DEPS hdmap::geo hdmap::projector_yaml
  PRIVATE_DEPS GeographicLib::GeographicLib)
