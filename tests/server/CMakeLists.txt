fdtune_test(test_problem problem_test.cpp)
target_link_libraries(test_problem PRIVATE fdtune::server)
fdtune_test(test_app_store app_store_test.cpp)
target_link_libraries(test_app_store PRIVATE fdtune::server)
