find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(lbmpc_cpp_tests
  test_osqp.cpp
  test_arm.cpp
  test_safetensors.cpp
  test_lstm.cpp
)
target_link_libraries(lbmpc_cpp_tests PRIVATE lbmpc_core osqp::osqp GTest::gtest_main)
target_compile_options(lbmpc_cpp_tests PRIVATE -Wall -Wextra)
target_compile_definitions(lbmpc_cpp_tests PRIVATE LBMPC_TEST_DATA_DIR="${CMAKE_CURRENT_BINARY_DIR}/data")
gtest_discover_tests(lbmpc_cpp_tests DISCOVERY_MODE PRE_TEST)

# The LSTM sources again, with Eigen's runtime malloc guard and assertions on: proves predict_into allocates nothing.
add_executable(lbmpc_lstm_no_alloc_tests
  test_lstm_no_alloc.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/safetensors.cpp
)
target_include_directories(lbmpc_lstm_no_alloc_tests PRIVATE "${PROJECT_SOURCE_DIR}/cpp/include")
target_link_libraries(lbmpc_lstm_no_alloc_tests PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(lbmpc_lstm_no_alloc_tests PRIVATE EIGEN_RUNTIME_NO_MALLOC)
target_compile_options(lbmpc_lstm_no_alloc_tests PRIVATE -Wall -Wextra -UNDEBUG)
gtest_discover_tests(lbmpc_lstm_no_alloc_tests DISCOVERY_MODE PRE_TEST)
