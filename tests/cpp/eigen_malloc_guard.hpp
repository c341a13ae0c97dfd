#pragma once
// Force-included into the allocation-test build of the core sources: Eigen's runtime malloc guard, with its
// assertion routed to a counter (eigen_assert is compiled out under NDEBUG otherwise).
#define EIGEN_RUNTIME_NO_MALLOC
void lbmpc_eigen_assertion_failed(const char* condition);
#define eigen_assert(condition) ((condition) ? static_cast<void>(0) : lbmpc_eigen_assertion_failed(#condition))
