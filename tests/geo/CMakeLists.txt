# geo_test: hdmap::geo (core/geo) against GeographicLib's published examples and Autoware's definitions.
# GeographicLib is linked directly because the tests recompute reference values with it.
hdmap_add_test(geo_test
  SOURCES map_projector_test.cpp
  DEPS hdmap::geo GeographicLib::GeographicLib
  LABELS unit)

# mapmeta_test: map_projector_info.yaml reading/writing and EGM2008 geoid files (tools/common).
hdmap_add_test(mapmeta_test
  SOURCES map_projector_yaml_test.cpp geoid_file_test.cpp
  DEPS hdmap::mapmeta
  LABELS unit)
