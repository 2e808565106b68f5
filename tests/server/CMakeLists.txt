fdtune_test(test_problem problem_test.cpp)
target_link_libraries(test_problem PRIVATE fdtune::server)
fdtune_test(test_app_store app_store_test.cpp)
target_link_libraries(test_app_store PRIVATE fdtune::server)
fdtune_test(test_app app_test.cpp)
target_link_libraries(test_app PRIVATE fdtune::server)
fdtune_test(test_server_workflows workflows_test.cpp)
target_link_libraries(test_server_workflows PRIVATE fdtune::server GTest::gmock)

# The network layer over real loopback connections, around a test double of the service.
fdtune_test(test_net net_http_test.cpp net_access_test.cpp net_websocket_test.cpp)
target_link_libraries(test_net PRIVATE fdtune::server)

# The real App behind the network layer: measure, design, simulate, cancel, restart, list again.
fdtune_test(test_net_app net_app_test.cpp)
target_link_libraries(test_net_app PRIVATE fdtune::server)

# docker/Dockerfile's RUN steps call only the scripts CI runs (no Docker engine needed), and the
# check rejects a Dockerfile that breaks each rule.
add_test(NAME dockerfile_check COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dockerfile_check.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(dockerfile_check PROPERTIES PASS_REGULAR_EXPRESSION "^ok: ")
add_test(NAME dockerfile_check_rejects
         COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/dockerfile_check.sh ${PROJECT_SOURCE_DIR}
                 ${CMAKE_CURRENT_SOURCE_DIR}/dockerfile_check_bad.Dockerfile)
set_tests_properties(dockerfile_check_rejects PROPERTIES
  PASS_REGULAR_EXPRESSION "FAIL: FROM ubuntu.*FAIL: RUN runs 'apt-get'.*FAIL: RUN calls scripts/bench.sh, which CI.*FAIL: RUN calls scripts/missing.sh, which does not exist.*FAIL: USER.*FAIL: HEALTHCHECK.*FAIL: VOLUME")

# `fdtune serve` as a process around the real App (needs the fdtune binary).
fdtune_test(test_net_serve net_serve_test.cpp)
target_link_libraries(test_net_serve PRIVATE fdtune::server)
add_dependencies(test_net_serve fdtune)

# scripts/examples (curl and Python) against a live `fdtune serve` (docs/API.md's walk-through).
add_test(NAME api_examples COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/api_examples_check.sh $<TARGET_FILE:fdtune> ${PROJECT_SOURCE_DIR})
set_tests_properties(api_examples PROPERTIES PASS_REGULAR_EXPRESSION "^ok: " TIMEOUT 300)
