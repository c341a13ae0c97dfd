#include "module.hpp"

namespace lbmpc::bindings {
void bind_controller(pybind11::module_& /*m*/) {}
}  // namespace lbmpc::bindings
