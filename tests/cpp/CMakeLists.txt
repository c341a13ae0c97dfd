find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(lbmpc_cpp_tests
  test_osqp.cpp
  test_arm.cpp
  test_condenser.cpp
  test_osqp_qp.cpp
  test_riccati.cpp
  test_inverse_kinematics.cpp
  test_residual_predictor.cpp
)
target_link_libraries(lbmpc_cpp_tests PRIVATE lbmpc_core osqp::osqp GTest::gtest_main)
target_compile_options(lbmpc_cpp_tests PRIVATE -Wall -Wextra)
target_compile_definitions(lbmpc_cpp_tests PRIVATE LBMPC_TEST_DATA_DIR="${CMAKE_CURRENT_BINARY_DIR}/data")
gtest_discover_tests(lbmpc_cpp_tests DISCOVERY_MODE PRE_TEST)
