# C++ benchmarks (targets are added by their issues; make bench runs them)
add_executable(lstm_latency lstm_latency.cpp)
target_link_libraries(lstm_latency PRIVATE lbmpc_core)
target_compile_options(lstm_latency PRIVATE -Wall -Wextra -Wpedantic)

add_executable(step_latency step_latency.cpp)
target_link_libraries(step_latency PRIVATE lbmpc_core)
target_compile_options(step_latency PRIVATE -Wall -Wextra -Wpedantic)

# make soak / CI (10^4 steps): nominal MPC and LB-MPC in closed loop with noise and resets; resident memory, bounds.
add_executable(soak soak.cpp)
target_link_libraries(soak PRIVATE lbmpc_core)
target_compile_options(soak PRIVATE -Wall -Wextra -Wpedantic)
