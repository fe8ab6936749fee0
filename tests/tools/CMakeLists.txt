# Simulator (tools/sim) tests. Unit: short routes, 16 beams, coarse azimuth; the CLI test runs
# hdmapctl as a process (integration, like the other CLI tests).
hdmap_add_test(sim_test
  SOURCES sim_geometry_test.cpp sim_sensors_test.cpp sim_scenario_test.cpp sim_evaluate_test.cpp
  DEPS hdmap::sim hdmap::logio hdmap::proto GeographicLib::GeographicLib TBB::tbb
  LABELS unit)

hdmap_add_test(sim_cli_test
  SOURCES sim_cli_test.cpp
  DEPS hdmap::logio nlohmann_json::nlohmann_json
  LABELS integration)
add_dependencies(sim_cli_test hdmapctl)
