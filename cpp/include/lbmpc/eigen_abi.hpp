#pragma once
// The Eigen configuration that is part of lbmpc's binary interface. The public classes hold Eigen objects, whose
// layout (alignment of fixed-size members) and heap allocator (std::malloc or Eigen's aligned one) follow
// EIGEN_MAX_STATIC_ALIGN_BYTES and EIGEN_MAX_ALIGN_BYTES. Left undefined, Eigen derives both from the SIMD flags
// (16 bytes by default, 32 with -mavx, 64 with -mavx512f), so a program compiled without the core's -march would
// read other offsets and free Eigen's aligned blocks with std::free. The core and every program that includes these
// headers therefore fix both to LBMPC_EIGEN_ALIGN_BYTES (the widest x86-64 SIMD register), whatever -march each is
// compiled with; a file compiled with other values stops here. The CMake target lbmpc::core adds the definitions to its
// consumers; CMakeLists.txt reads the value from this line.
#define LBMPC_EIGEN_ALIGN_BYTES 64

#include <Eigen/Core>

#if !defined(EIGEN_MAX_ALIGN_BYTES) || !defined(EIGEN_MAX_STATIC_ALIGN_BYTES) || \
    EIGEN_MAX_ALIGN_BYTES != LBMPC_EIGEN_ALIGN_BYTES || EIGEN_MAX_STATIC_ALIGN_BYTES != LBMPC_EIGEN_ALIGN_BYTES
#error "lbmpc: compile every file that includes Eigen with -DEIGEN_MAX_ALIGN_BYTES=64 -DEIGEN_MAX_STATIC_ALIGN_BYTES=64 (the core's binary interface, whatever -march; target_link_libraries(... lbmpc::core) adds them)"
#endif
