hdmap_add_test(hdmapctl_register_test
  SOURCES hdmapctl_register_test.cpp
  DEPS hdmap::core hdmap::cloud_io nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(hdmapctl_register_test hdmapctl)

hdmap_add_test(hdmapctl_tiles_file_test
  SOURCES hdmapctl_tiles_file_test.cpp
  DEPS hdmap::codec hdmap::core hdmap::pcl nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(hdmapctl_tiles_file_test hdmapctl)

hdmap_add_test(hdmapctl_pipeline_test
  SOURCES hdmapctl_pipeline_test.cpp
  DEPS hdmap::core nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(hdmapctl_pipeline_test hdmapctl)

hdmap_add_test(client_log_file_test
  SOURCES log_file_test.cpp
  DEPS hdmap::client hdmap::logio hdmap::digest)
