# One GoogleTest executable per area; every test is registered with CTest.
function(fdtune_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE fdtune::engine fdtune::testing GTest::gmock GTest::gtest GTest::gtest_main fdtune_warnings)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR}/tests)
  target_compile_definitions(${name} PRIVATE
    FDTUNE_SOURCE_DIR="${PROJECT_SOURCE_DIR}" FDTUNE_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

add_subdirectory(engine)
add_subdirectory(synthesis)
add_subdirectory(models)
add_subdirectory(server)
add_subdirectory(cli)
add_subdirectory(web)

# Docs, code, tests and benchmark text describe the software, not the history of its making.
add_test(NAME docs.history_words COMMAND bash ${PROJECT_SOURCE_DIR}/tests/docs/history_words_test.sh ${PROJECT_SOURCE_DIR})
