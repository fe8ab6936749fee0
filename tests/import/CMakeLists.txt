# Importers, map directories and map building (tools/import). Unit: fixtures the tests write (fake
# KITTI raw/odometry folders, cloud sequences, tiny Autoware maps) plus the KITTI 07 keyframes of
# ../shared/data/real when present (skipped otherwise). The CLI test runs hdmapctl as a process.
hdmap_add_test(import_test
  SOURCES
    map_dir_test.cpp
    pose_file_test.cpp
    importers_test.cpp
    map_build_test.cpp
    autoware_test.cpp
    kitti07_real_test.cpp
    deskew_real_test.cpp
  DEPS hdmap::import hdmap::mapdir hdmap::mapmeta hdmap::codec hdmap::logio hdmap::cloud_io hdmap::geo hdmap::core
  LABELS unit)

hdmap_add_test(hdmapctl_import_test
  SOURCES hdmapctl_import_test.cpp
  DEPS hdmap::import hdmap::geo hdmap::core nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(hdmapctl_import_test hdmapctl)
