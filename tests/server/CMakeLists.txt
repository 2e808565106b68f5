fdtune_test(test_problem problem_test.cpp)
target_link_libraries(test_problem PRIVATE fdtune::server)
fdtune_test(test_server_workflows workflows_test.cpp)
target_link_libraries(test_server_workflows PRIVATE fdtune::server GTest::gmock)
