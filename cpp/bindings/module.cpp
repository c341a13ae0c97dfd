#include "module.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "lbmpc C++ core: flexible arm model, LSTM forward pass, condensed MPC (active-set QP or OSQP)";
  lbmpc::bindings::bind_arm(m);
  lbmpc::bindings::bind_residual(m);
  lbmpc::bindings::bind_lstm(m);
  lbmpc::bindings::bind_controller(m);
  lbmpc::bindings::bind_reference(m);
}
