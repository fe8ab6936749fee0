# hdmap_logio: the drive-log file format (docs/formats.md, "Drive logs"): streaming LogWriter /
# LogReader over chunked, CRC-checked protobuf messages, LiDAR point packing and message validation.
hdmap_add_library(hdmap_logio
  SOURCES
    src/log_writer.cpp
    src/log_reader.cpp
    src/lidar_points.cpp
    src/log_validation.cpp
    src/frame_geometry.cpp
  PUBLIC_DEPS hdmap::logformat hdmap::proto hdmap::core hdmap::geo Eigen3::Eigen
  PRIVATE_DEPS nlohmann_json::nlohmann_json)
