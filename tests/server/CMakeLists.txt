fdtune_test(test_problem problem_test.cpp)
target_link_libraries(test_problem PRIVATE fdtune::server)
