function(fdtune_model_test name)
  fdtune_test(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE fdtune::models)
endfunction()

fdtune_model_test(test_kinematics kinematics_test.cpp)
fdtune_model_test(test_simbody_check simbody_check_test.cpp)
fdtune_model_test(test_cylindrical_arm cylindrical_arm_test.cpp)
fdtune_model_test(test_motor_driver motor_driver_test.cpp)
