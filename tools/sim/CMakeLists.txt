# hdmap_sim: the drive simulator (procedural street, LiDAR/GNSS/INS, change and dynamic truth) and
# its output (drive log through hdmap_logio + truth files, docs/formats.md "Simulator truth").
# Run as `hdmapctl sim ...`.
hdmap_add_library(hdmap_sim
  SOURCES
    src/geometry.cpp
    src/ground.cpp
    src/route.cpp
    src/world.cpp
    src/city.cpp
    src/changes.cpp
    src/mask.cpp
    src/actors.cpp
    src/inject.cpp
    src/sensors.cpp
    src/simulator.cpp
    src/output.cpp
    src/evaluate.cpp
  PUBLIC_DEPS hdmap::core hdmap::proto GeographicLib::GeographicLib
  PRIVATE_DEPS hdmap::logio TBB::tbb nlohmann_json::nlohmann_json)
