# hdmap_projector_yaml: Autoware's map_projector_info.yaml as text <-> core::ProjectorInfo, the one
# codec of a map's geo-referencing: the server stores MapInfo.projector_yaml in this form and the
# tools read and write the file (hdmap_mapmeta adds the file access). yaml-cpp only; no files.
hdmap_add_library(hdmap_projector_yaml
  SOURCES src/projector_yaml.cpp
  PUBLIC_DEPS hdmap::geo
  PRIVATE_DEPS yaml-cpp)
