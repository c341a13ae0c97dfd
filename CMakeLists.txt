cmake_minimum_required(VERSION 3.18)
project(lbmpc VERSION 0.1.0 LANGUAGES C CXX)

option(LBMPC_BUILD_PYTHON "Build the pybind11 module lbmpc._core" ON)
option(LBMPC_BUILD_TESTS "Build the C++ unit tests (GoogleTest, run by ctest)" OFF)
option(LBMPC_BUILD_BENCH "Build the C++ benchmarks in bench/" OFF)
option(LBMPC_SANITIZE "Build everything with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(LBMPC_NATIVE "Compile for this machine's CPU (-march=native); turn off for portable wheels" ON)
option(LBMPC_BUILD_FUZZ "Build the libFuzzer harnesses in fuzz/ (clang only)" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

if(LBMPC_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()
if(LBMPC_NATIVE)
  add_compile_options(-march=native)
  # GCC 12 reports false -Wmaybe-uninitialized inside its own AVX-512 intrinsics (_mm512_undefined_*) whenever
  # Eigen's vectorized kernels are instantiated with -march=native; fixed in GCC 13.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    add_compile_options($<$<COMPILE_LANGUAGE:CXX>:-Wno-maybe-uninitialized>)
    if(LBMPC_SANITIZE)
      # Under the sanitizers the same false positive surfaces as -Wuninitialized (on `__m512d __Y = __Y;`).
      add_compile_options($<$<COMPILE_LANGUAGE:CXX>:-Wno-uninitialized>)
    endif()
  endif()
endif()

# Eigen's alignment is part of our binary interface (cpp/include/lbmpc/eigen_abi.hpp, the one definition of the
# value): every target here is compiled with it, and lbmpc::core hands it to consumers.
file(STRINGS "${PROJECT_SOURCE_DIR}/cpp/include/lbmpc/eigen_abi.hpp" _lbmpc_align
     REGEX "^#define LBMPC_EIGEN_ALIGN_BYTES [0-9]+$")
string(REGEX REPLACE ".* " "" LBMPC_EIGEN_ALIGN_BYTES "${_lbmpc_align}")
set(LBMPC_EIGEN_ABI_DEFINITIONS
    EIGEN_MAX_ALIGN_BYTES=${LBMPC_EIGEN_ALIGN_BYTES} EIGEN_MAX_STATIC_ALIGN_BYTES=${LBMPC_EIGEN_ALIGN_BYTES})
add_compile_definitions(${LBMPC_EIGEN_ABI_DEFINITIONS})

find_package(Eigen3 3.4 QUIET NO_MODULE)
if(NOT Eigen3_FOUND)
  message(FATAL_ERROR "Eigen 3.4 not found. On Debian/Ubuntu: apt-get install libeigen3-dev "
                      "(or set Eigen3_DIR to a folder with Eigen3Config.cmake).")
endif()
find_package(nlohmann_json 3.10 QUIET)
if(NOT nlohmann_json_FOUND)
  message(FATAL_ERROR "nlohmann_json not found. On Debian/Ubuntu: apt-get install nlohmann-json3-dev.")
endif()

include(cmake/osqp.cmake)

# ---- the C++ core: one library, sources listed explicitly -------------------------------------------
add_library(lbmpc_core STATIC
  cpp/src/arm_params.cpp
  cpp/src/arm.cpp
  cpp/src/cantilever_modes.cpp
  cpp/src/safetensors.cpp
  cpp/src/lstm.cpp
  cpp/src/lstm_file.cpp
  cpp/src/lstm_kernels.cpp
  cpp/src/worker_team.cpp
  cpp/src/condenser.cpp
  cpp/src/osqp_qp.cpp
  cpp/src/active_set_qp.cpp
  cpp/src/qp_solver.cpp
  cpp/src/inverse_kinematics.cpp
  cpp/src/riccati.cpp
  cpp/src/residual_model.cpp
  cpp/src/lstm_residual_model.cpp
  cpp/src/residual_predictor.cpp
  cpp/src/controller.cpp
  cpp/src/reference_motion.cpp
)
include(GNUInstallDirs)
target_include_directories(lbmpc_core PUBLIC "$<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/cpp/include>"
                                             "$<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>")
# nlohmann_json is header-only and used by the sources alone: not a requirement of the installed package.
target_link_libraries(lbmpc_core PUBLIC Eigen3::Eigen
                                 PRIVATE $<BUILD_INTERFACE:nlohmann_json::nlohmann_json> osqp::osqp)
target_compile_definitions(lbmpc_core INTERFACE ${LBMPC_EIGEN_ABI_DEFINITIONS})
target_compile_features(lbmpc_core PUBLIC cxx_std_17)
target_compile_options(lbmpc_core PRIVATE -Wall -Wextra -Wpedantic)
set_target_properties(lbmpc_core PROPERTIES POSITION_INDEPENDENT_CODE ON EXPORT_NAME core)
add_library(lbmpc::core ALIAS lbmpc_core)

# ---- C++ package: cmake --install <build> [--prefix P] installs headers, liblbmpc_core.a (+ liblbmpc_osqp.a, which
# it links) and lib/cmake/lbmpc, for find_package(lbmpc CONFIG REQUIRED) + target_link_libraries(app lbmpc::core).
# Component "cpp", the default; the Python module is component "python", installed only when asked for (the wheel).
include(CMakePackageConfigHelpers)
set(LBMPC_CMAKE_DIR "${CMAKE_INSTALL_LIBDIR}/cmake/lbmpc")
install(TARGETS lbmpc_core osqp_vendored EXPORT lbmpcTargets
        ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}" COMPONENT cpp)
install(DIRECTORY cpp/include/lbmpc DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}" COMPONENT cpp)
install(EXPORT lbmpcTargets NAMESPACE lbmpc:: DESTINATION "${LBMPC_CMAKE_DIR}" COMPONENT cpp)
configure_package_config_file(cmake/lbmpcConfig.cmake.in "${PROJECT_BINARY_DIR}/lbmpcConfig.cmake"
                              INSTALL_DESTINATION "${LBMPC_CMAKE_DIR}")
write_basic_package_version_file("${PROJECT_BINARY_DIR}/lbmpcConfigVersion.cmake" COMPATIBILITY SameMinorVersion)
install(FILES "${PROJECT_BINARY_DIR}/lbmpcConfig.cmake" "${PROJECT_BINARY_DIR}/lbmpcConfigVersion.cmake"
        DESTINATION "${LBMPC_CMAKE_DIR}" COMPONENT cpp)

# ---- Python module -------------------------------------------------------------------------------
if(LBMPC_BUILD_PYTHON)
  find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core
    cpp/bindings/module.cpp
    cpp/bindings/bind_arm.cpp
    cpp/bindings/bind_residual.cpp
    cpp/bindings/python_residual_model.cpp
    cpp/bindings/bind_lstm.cpp
    cpp/bindings/bind_controller.cpp
    cpp/bindings/bind_reference.cpp
  )
  target_link_libraries(_core PRIVATE lbmpc_core)
  target_compile_options(_core PRIVATE -Wall -Wextra)
  install(TARGETS _core LIBRARY DESTINATION lbmpc COMPONENT python EXCLUDE_FROM_ALL)
endif()

# ---- C++ tests and benchmarks ----------------------------------------------------------------------
if(LBMPC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests/cpp)
endif()
if(LBMPC_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(LBMPC_BUILD_FUZZ)
  add_subdirectory(fuzz)
endif()
