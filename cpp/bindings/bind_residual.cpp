#include <pybind11/stl.h>

#include "lbmpc/lstm.hpp"
#include "lbmpc/residual_model.hpp"
#include "module.hpp"
#include "numpy_arrays.hpp"

namespace lbmpc::bindings {

void bind_residual(py::module_& m) {
  py::class_<FeatureLayout>(
      m, "FeatureLayout",
      "Where a residual model's feature row keeps x_k, dx_k and u_k: the one definition (C++ residual_model.hpp) that "
      "the controller and the training code share. Row k: sample k; a window of p rows predicts dx_{k+1}.")
      .def_static("of", &FeatureLayout::of, py::arg("feature_set"), py::arg("nx"), py::arg("nu") = 2,
                  "The layout of a feature set (\"paper\": [dx, u]; \"state\": [x, dx, u]); ValueError if unknown.")
      .def_readonly("feature_set", &FeatureLayout::feature_set)
      .def_readonly("nx", &FeatureLayout::nx)
      .def_readonly("nu", &FeatureLayout::nu)
      .def_readonly("x_column", &FeatureLayout::x_column, "first column of x_k; -1 if the set has no state")
      .def_readonly("dx_column", &FeatureLayout::dx_column, "first column of dx_k")
      .def_readonly("u_column", &FeatureLayout::u_column, "first column of u_k")
      .def_readonly("width", &FeatureLayout::width, "columns per row (n_in)")
      .def_property_readonly("has_state", &FeatureLayout::has_state)
      .def("__repr__", [](const FeatureLayout& l) {
        return "FeatureLayout(feature_set='" + l.feature_set + "', nx=" + std::to_string(l.nx) +
               ", nu=" + std::to_string(l.nu) + ", x_column=" + std::to_string(l.x_column) +
               ", dx_column=" + std::to_string(l.dx_column) + ", u_column=" + std::to_string(l.u_column) +
               ", width=" + std::to_string(l.width) + ")";
      });
  py::tuple sets(kFeatureSets.size());
  for (std::size_t i = 0; i < kFeatureSets.size(); ++i) sets[i] = py::str(kFeatureSets[i]);
  m.attr("FEATURE_SETS") = sets;
  using L = LstmLimits;
  py::dict limits;
  limits["hidden"] = py::make_tuple(L::min_hidden, L::max_hidden);
  limits["layers"] = py::make_tuple(L::min_layers, L::max_layers);
  limits["window"] = py::make_tuple(L::min_window, L::max_window);
  limits["nx"] = py::make_tuple(L::min_nx, L::max_nx);
  m.attr("LSTM_LIMITS") = limits;
}

}  // namespace lbmpc::bindings
