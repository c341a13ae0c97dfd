#include "python_residual_model.hpp"

#include <pybind11/eigen.h>

#include <string>
#include <utility>

#include "lbmpc/lstm_residual_model.hpp"
#include "numpy_arrays.hpp"

namespace lbmpc::bindings {

namespace {

template <class T>
T required_attribute(const py::object& model, const char* name, const char* expected) {
  if (!py::hasattr(model, name)) {
    throw py::value_error(std::string("residual model: attribute '") + name + "' (" + expected + ") is missing");
  }
  try {
    return model.attr(name).cast<T>();
  } catch (const py::cast_error&) {
    throw py::value_error(std::string("residual model: attribute '") + name + "': expected " + expected + ", got " +
                          std::string(py::str(py::type::of(model.attr(name)).attr("__name__"))));
  }
}

/// The window as a fresh (p, n_in) numpy array (a copy: Python may keep it).
py::array_t<double> window_array(const Eigen::Ref<const Eigen::MatrixXd>& window) {
  py::array_t<double> a({window.rows(), window.cols()});
  auto view = a.mutable_unchecked<2>();
  for (Eigen::Index r = 0; r < window.rows(); ++r) {
    for (Eigen::Index c = 0; c < window.cols(); ++c) view(r, c) = window(r, c);
  }
  return a;
}

/// A model's output as a (rows, cols) float64 matrix (cols < 0: a (rows,) vector) like to_matrix / to_vector, except
/// that NaN and inf pass: the controller refuses a non-finite prediction itself (the nominal model for that sample),
/// as for a C++ model.
Eigen::MatrixXd model_output(const py::handle& value, const char* name, Eigen::Index rows, Eigen::Index cols) {
  const DoubleArray a = to_double_array(value, name);
  const bool vector = cols < 0;
  if (a.ndim() != (vector ? 1 : 2) || a.shape(0) != rows || (!vector && a.shape(1) != cols)) {
    if (vector) to_vector(value, name, rows);  // raises the shape error
    to_matrix(value, name, rows, cols);
  }
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  return Eigen::Map<const RowMajor>(a.data(), rows, vector ? 1 : cols);
}

}  // namespace

std::unique_ptr<ResidualModel> residual_model_from_python(const py::handle& object, int nu, const char* name) {
  if (py::isinstance<Lstm>(object)) return std::make_unique<LstmResidualModel>(object.cast<const Lstm&>());
  if (py::hasattr(object, "predict") && PyCallable_Check(object.attr("predict").ptr())) {
    return std::make_unique<PythonResidualModel>(py::reinterpret_borrow<py::object>(object), nu);
  }
  throw py::type_error(std::string(name) +
                       ": expected an lbmpc.Lstm or a residual model with a predict(window) method, got " +
                       std::string(py::str(py::type::of(object).attr("__name__"))));
}

PythonResidualModel::PythonResidualModel(py::object model, int nu) : model_(std::move(model)), nu_(nu) {
  info_.feature_set = required_attribute<std::string>(model_, "feature_set", "\"paper\" or \"state\"");
  info_.window = required_attribute<int>(model_, "window", "an int >= 1");
  const int nx = required_attribute<int>(model_, "nx", "an int >= 1");
  info_.dt = required_attribute<double>(model_, "dt", "a sampling time [s]");
  info_.nominal_fingerprint = required_attribute<std::string>(model_, "nominal_fingerprint", "a str");
  info_.n_out = nx;
  info_.n_in = FeatureLayout::of(info_.feature_set, nx, nu).width;
  has_row_jacobian_ = py::hasattr(model_, "row_jacobian") && PyCallable_Check(model_.attr("row_jacobian").ptr());
}

PythonResidualModel::~PythonResidualModel() {
  py::gil_scoped_acquire gil;
  model_ = py::object();
}

void PythonResidualModel::predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window,
                                       Eigen::Ref<Eigen::VectorXd> out) {
  py::gil_scoped_acquire gil;
  out = model_output(model_.attr("predict")(window_array(window)), "residual model: predict(window)", info_.n_out, -1);
}

void PythonResidualModel::row_jacobian_into(const Eigen::Ref<const Eigen::MatrixXd>& window,
                                            Eigen::Ref<Eigen::MatrixXd> d_x, Eigen::Ref<Eigen::MatrixXd> d_u) {
  py::gil_scoped_acquire gil;
  const py::object result = model_.attr("row_jacobian")(window_array(window));
  const auto pair = result.cast<py::tuple>();
  if (pair.size() != 2) throw py::value_error("residual model: row_jacobian(window) must return (d_x, d_u)");
  d_x = model_output(pair[0], "residual model: row_jacobian d_x", info_.n_out, info_.n_out);
  d_u = model_output(pair[1], "residual model: row_jacobian d_u", info_.n_out, nu_);
}

}  // namespace lbmpc::bindings
