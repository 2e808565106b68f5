# fdtune::testing: fixtures for the tests and benchmarks (synthetic frequency-sampled SDP instances,
# a parametric plant family with known dynamics); not part of the engine's API.
add_library(fdtune_testing
  src/synthetic.cpp
  src/plant_family.cpp
)
add_library(fdtune::testing ALIAS fdtune_testing)
target_include_directories(fdtune_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(fdtune_testing PUBLIC fdtune::engine PRIVATE fdtune_warnings)
