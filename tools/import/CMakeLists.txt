# hdmap_mapdir: map directories (map.yaml + map_projector_info.yaml + tiles/<ix>_<iy>.tile exact
# blobs; docs/formats.md "Map directories"). File I/O over the codec and hdmap_mapmeta (Autoware's
# projector file, which lives in tools/common), hence tools/.
hdmap_add_library(hdmap_mapdir
  SOURCES src/map_dir.cpp src/tile_accumulator.cpp src/file_util.cpp
  PUBLIC_DEPS hdmap::codec hdmap::geo hdmap::core
  PRIVATE_DEPS hdmap::mapmeta yaml-cpp)

# hdmap_import: drive-log importers (KITTI raw/odometry, cloud sequences), the map builder
# (drive log -> map directory, optional NDT refinement) and the Autoware point cloud map
# import/export. The CLI (client/hdmapctl import_cmd.cpp, map_cmd.cpp) only parses flags.
hdmap_add_library(hdmap_import
  SOURCES
    src/pose_file.cpp
    src/log_emit.cpp
    src/importers.cpp
    src/map_builder.cpp
    src/autoware.cpp
    src/store_import.cpp
  PUBLIC_DEPS hdmap::mapdir hdmap::cloud_io hdmap::logio hdmap::core hdmap::storage
  PRIVATE_DEPS hdmap::mapmeta hdmap::digest yaml-cpp)
