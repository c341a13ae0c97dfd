#include "module.hpp"

namespace lbmpc::bindings {
void bind_lstm(pybind11::module_& /*m*/) {}
}  // namespace lbmpc::bindings
