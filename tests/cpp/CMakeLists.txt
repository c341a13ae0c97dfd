find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(lbmpc_cpp_tests
  test_osqp.cpp
  test_arm.cpp
  test_safetensors.cpp
  test_lstm.cpp
  test_lstm_kernels.cpp
  test_worker_team.cpp
  test_condenser.cpp
  test_osqp_qp.cpp
  test_active_set_qp.cpp
  test_riccati.cpp
  test_inverse_kinematics.cpp
  test_residual_model.cpp
  test_residual_predictor.cpp
  test_controller.cpp
  test_reference_motion.cpp
)
target_link_libraries(lbmpc_cpp_tests PRIVATE lbmpc_core osqp::osqp GTest::gtest_main)
target_compile_options(lbmpc_cpp_tests PRIVATE -Wall -Wextra)
target_compile_definitions(lbmpc_cpp_tests PRIVATE LBMPC_TEST_DATA_DIR="${CMAKE_CURRENT_BINARY_DIR}/data")
gtest_discover_tests(lbmpc_cpp_tests DISCOVERY_MODE PRE_TEST)

# The LSTM sources again, with Eigen's runtime malloc guard and assertions on: proves predict_into allocates nothing.
add_executable(lbmpc_lstm_no_alloc_tests
  test_lstm_no_alloc.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm_file.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm_kernels.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/worker_team.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm_residual_model.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/residual_model.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/safetensors.cpp
)
target_include_directories(lbmpc_lstm_no_alloc_tests PRIVATE "${PROJECT_SOURCE_DIR}/cpp/include")
target_link_libraries(lbmpc_lstm_no_alloc_tests PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json GTest::gtest_main)
target_compile_definitions(lbmpc_lstm_no_alloc_tests PRIVATE EIGEN_RUNTIME_NO_MALLOC)
target_compile_options(lbmpc_lstm_no_alloc_tests PRIVATE -Wall -Wextra -UNDEBUG)
gtest_discover_tests(lbmpc_lstm_no_alloc_tests DISCOVERY_MODE PRE_TEST)
# Allocation tests: the core sources compiled a second time with Eigen's runtime malloc guard force-included.
# Not in sanitizer builds: ASan owns malloc (the counting malloc is off there) and the second copy doubles the
# slow ASan build; the Release build runs them.
if(NOT LBMPC_SANITIZE)
  get_target_property(lbmpc_core_sources lbmpc_core SOURCES)
  list(TRANSFORM lbmpc_core_sources PREPEND "${PROJECT_SOURCE_DIR}/")
  set(lbmpc_malloc_guard "SHELL:-include ${CMAKE_CURRENT_SOURCE_DIR}/eigen_malloc_guard.hpp")
  add_library(lbmpc_core_malloc_guard STATIC ${lbmpc_core_sources})
  target_include_directories(lbmpc_core_malloc_guard PUBLIC "${PROJECT_SOURCE_DIR}/cpp/include")
  target_link_libraries(lbmpc_core_malloc_guard PUBLIC Eigen3::Eigen PRIVATE nlohmann_json::nlohmann_json osqp::osqp)
  target_compile_options(lbmpc_core_malloc_guard PUBLIC ${lbmpc_malloc_guard})
  add_executable(lbmpc_no_alloc_tests test_no_alloc.cpp)
  target_link_libraries(lbmpc_no_alloc_tests PRIVATE lbmpc_core_malloc_guard osqp::osqp GTest::gtest_main)
  target_compile_options(lbmpc_no_alloc_tests PRIVATE -Wall -Wextra)
  gtest_discover_tests(lbmpc_no_alloc_tests DISCOVERY_MODE PRE_TEST)
  add_executable(lbmpc_reference_no_alloc_tests test_reference_motion_no_alloc.cpp)
  target_link_libraries(lbmpc_reference_no_alloc_tests PRIVATE lbmpc_core_malloc_guard GTest::gtest_main)
  target_compile_options(lbmpc_reference_no_alloc_tests PRIVATE -Wall -Wextra)
  gtest_discover_tests(lbmpc_reference_no_alloc_tests DISCOVERY_MODE PRE_TEST)
endif()
