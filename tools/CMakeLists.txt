add_subdirectory(common)
add_subdirectory(sim)
add_subdirectory(import)
add_subdirectory(bench)
