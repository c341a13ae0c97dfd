#include <algorithm>
#include <pybind11/eigen.h>
#include <pybind11/stl.h>

#include "lbmpc/lstm.hpp"
#include "lbmpc/safetensors.hpp"
#include "module.hpp"
#include "numpy_arrays.hpp"

namespace lbmpc::bindings {

namespace {

std::string path_string(const py::object& path) {
  return py::str(py::module_::import("os").attr("fspath")(path)).cast<std::string>();
}

}  // namespace

void bind_lstm(py::module_& m) {
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const FileOpenError& e) {
      PyErr_SetString(e.not_found() ? PyExc_FileNotFoundError : PyExc_OSError, e.what());
    } catch (const FileFormatError& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });

  py::class_<Lstm>(m, "Lstm",
                   "Residual LSTM forward pass: raw feature window (window, n_in) -> raw residual (n_out,). The gate "
                   "weights are float32 or bfloat16 (precision, chosen at load; products and sums in float32).")
      .def_static(
          "load",
          [](const py::object& path, const std::string& precision) {
            return Lstm::load(path_string(path), parse_precision(precision, "Lstm.load: precision"));
          },
          py::arg("path"), py::arg("precision") = precision_name(kDefaultLstmPrecision),
          "Load and validate a .safetensors file written by lbmpc.learning.export (OSError / ValueError); "
          "precision: \"float32\" (the file's weights) or \"bfloat16\" (rounded to nearest, half the bytes, the "
          "default: within 0.04 % of float32 on the paper's model).")
      .def_static(
          "random",
          [](const std::string& feature_set, int nx, int window, int hidden, int layers, double dt,
             const std::string& nominal_fingerprint, std::uint64_t seed, double output_scale,
             const std::string& precision) {
            LstmMetadata meta;
            meta.feature_set = feature_set;
            meta.nx = nx;
            meta.window = window;
            meta.hidden = hidden;
            meta.layers = layers;
            meta.dt = dt;
            meta.nominal_fingerprint = nominal_fingerprint;
            return Lstm::random(meta, seed, output_scale, parse_precision(precision, "Lstm.random: precision"));
          },
          py::kw_only(), py::arg("feature_set") = "paper", py::arg("nx") = 8, py::arg("window") = 5,
          py::arg("hidden") = 64, py::arg("layers") = 2, py::arg("dt") = 0.01, py::arg("nominal_fingerprint") = "",
          py::arg("seed") = 0, py::arg("output_scale") = 1.0, py::arg("precision") = "float32",
          "Random weights and normalization (benchmarks, tests); output_scale (> 0) multiplies every output.")
      .def(
          "save", [](const Lstm& self, const py::object& path) { self.save(path_string(path)); }, py::arg("path"),
          "Write the model in the format load() reads (float32 models only: RuntimeError otherwise).")
      .def(
          "with_precision",
          [](const Lstm& self, const std::string& precision) {
            return self.with_precision(parse_precision(precision, "Lstm.with_precision: precision"));
          },
          py::arg("precision"), "The same float32 weights in another precision (RuntimeError from a reduced one).")
      .def_property_readonly(
          "precision", [](const Lstm& self) { return std::string(precision_name(self.precision())); },
          "storage of the gate weights: \"float32\" or \"bfloat16\"")
      .def(
          "predict_autoregressive",
          [](Lstm& self, const py::object& rows, int count, int feedback_column) {
            Eigen::MatrixXd matrix = to_matrix(rows, "rows", -1, self.n_in());
            Eigen::MatrixXd outputs(self.n_out(), std::max(count, 1));
            self.predict_autoregressive_into(matrix, count, feedback_column, outputs);
            return py::make_tuple(Eigen::MatrixXd(outputs.transpose()), matrix);
          },
          py::arg("rows"), py::arg("count"), py::arg("feedback_column"),
          "count windows over rows (>= count + window - 1, n_in): window l = rows l..l+window-1; its output is "
          "fed back into row l+window, columns feedback_column.. (if it exists). Returns (outputs (count, n_out), "
          "rows with the feedback).")
      .def(
          "predict",
          [](Lstm& self, const py::object& window) {
            return self.predict(to_matrix(window, "window", self.window(), self.n_in()));
          },
          py::arg("window"), "Raw features (window, n_in), oldest row first -> raw residual dx (n_out,).")
      .def_property_readonly("window", &Lstm::window)
      .def_property_readonly("n_in", &Lstm::n_in)
      .def_property_readonly("n_out", &Lstm::n_out)
      .def_property_readonly("hidden", &Lstm::hidden)
      .def_property_readonly("layers", &Lstm::layers)
      .def_property_readonly("feature_set", [](const Lstm& self) { return self.metadata().feature_set; })
      .def_property_readonly("nx", [](const Lstm& self) { return self.metadata().nx; })
      .def_property_readonly("dt", [](const Lstm& self) { return self.metadata().dt; })
      .def_property_readonly("nominal_fingerprint",
                             [](const Lstm& self) { return self.metadata().nominal_fingerprint; })
      .def_property_readonly("weight_bytes", &Lstm::weight_bytes,
                             "weight storage (gate matrices in the precision, the rest float32) [bytes]")
      .def("__repr__", [](const Lstm& self) {
        return "Lstm(feature_set='" + self.metadata().feature_set + "', window=" + std::to_string(self.window()) +
               ", n_in=" + std::to_string(self.n_in()) + ", n_out=" + std::to_string(self.n_out()) +
               ", hidden=" + std::to_string(self.hidden()) + ", layers=" + std::to_string(self.layers()) +
               ", precision='" + precision_name(self.precision()) + "')";
      });
}

}  // namespace lbmpc::bindings
