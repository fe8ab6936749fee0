hdmap_add_test(layering_test SOURCES layering_test.cpp LABELS unit)
