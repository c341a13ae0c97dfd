#include "module.hpp"

namespace lbmpc::bindings {
void bind_arm(pybind11::module_& /*m*/) {}
}  // namespace lbmpc::bindings
