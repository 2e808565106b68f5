fdtune_test(test_synthesis design_test.cpp)
fdtune_test(test_pid_tune pid_tune_test.cpp)
fdtune_test(test_design_certify certify_test.cpp)
fdtune_test(test_design_channels channels_test.cpp)
