# libFuzzer harness of the weight-file reader (LBMPC_BUILD_FUZZ=ON, clang; `make fuzz` builds it in build/fuzz).
# The reader's sources are compiled again here with coverage instrumentation and ASan + UBSan: the files that
# Lstm::load needs (as for tests/cpp's lbmpc_lstm_no_alloc_tests; a file that takes over part of it belongs in both
# lists). Only these: the whole core with these flags would cost about 3 min of CPU per build.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "LBMPC_BUILD_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++ "
                      "-DCMAKE_C_COMPILER=clang (Debian: apt-get install clang libclang-rt-dev).")
endif()

set(lbmpc_fuzz_flags -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)
add_executable(lstm_load_fuzzer
  lstm_load_fuzzer.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm_file.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/lstm_kernels.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/worker_team.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/residual_model.cpp
  ${PROJECT_SOURCE_DIR}/cpp/src/safetensors.cpp
)
target_include_directories(lstm_load_fuzzer PRIVATE "${PROJECT_SOURCE_DIR}/cpp/include")
target_link_libraries(lstm_load_fuzzer PRIVATE Eigen3::Eigen nlohmann_json::nlohmann_json)
target_compile_options(lstm_load_fuzzer PRIVATE ${lbmpc_fuzz_flags} -Wall -Wextra -Wpedantic)
target_link_options(lstm_load_fuzzer PRIVATE ${lbmpc_fuzz_flags})
