fdtune_test(test_problem problem_test.cpp)
target_link_libraries(test_problem PRIVATE fdtune::server)
fdtune_test(test_server_workflows workflows_test.cpp)
target_link_libraries(test_server_workflows PRIVATE fdtune::server GTest::gmock)

# The network layer over real loopback connections, around a test double of the service.
fdtune_test(test_net net_http_test.cpp net_access_test.cpp net_websocket_test.cpp)
target_link_libraries(test_net PRIVATE fdtune::server)
