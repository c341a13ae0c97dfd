# A program that uses the *installed* lbmpc C++ package, with the consumer's own compiler flags:
#   cmake --install build/release --prefix /opt/lbmpc      (or any prefix)
#   cmake -S examples/cpp -B build/example -DCMAKE_PREFIX_PATH=/opt/lbmpc && cmake --build build/example
#   build/example/arm_lbmpc model.safetensors
cmake_minimum_required(VERSION 3.18)
project(lbmpc_example LANGUAGES CXX)

find_package(lbmpc 0.1 CONFIG REQUIRED)

add_executable(arm_lbmpc arm_lbmpc.cpp)
target_link_libraries(arm_lbmpc PRIVATE lbmpc::core)  # headers, Eigen, C++17, Eigen's alignment, the libraries
target_compile_options(arm_lbmpc PRIVATE -Wall -Wextra -Wpedantic)
