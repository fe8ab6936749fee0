# hdmap_logio: the drive-log file format (docs/formats.md, "Drive logs"): streaming LogWriter /
# LogReader over chunked, CRC-checked protobuf messages, LiDAR point packing and message validation.
# zlib provides crc32; libprotobuf-dev depends on zlib1g-dev, so it is always installed with it.
hdmap_add_library(hdmap_logio
  SOURCES
    src/log_format.cpp
    src/log_writer.cpp
    src/log_reader.cpp
    src/lidar_points.cpp
    src/log_validation.cpp
    src/frame_geometry.cpp
  PUBLIC_DEPS hdmap::proto hdmap::core hdmap::geo Eigen3::Eigen
  PRIVATE_DEPS ZLIB::ZLIB)
