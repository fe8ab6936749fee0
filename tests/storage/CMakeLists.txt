# logio_test: the drive-log format (storage/log, hdmap::logio). zlib is linked directly because the
# tests re-encode the documented layout independently of the library.
hdmap_add_test(logio_test
  SOURCES log_io_test.cpp lidar_points_test.cpp log_validation_test.cpp
  DEPS hdmap::logio ZLIB::ZLIB
  LABELS unit)
