fdtune_test(test_synthesis design_test.cpp)
