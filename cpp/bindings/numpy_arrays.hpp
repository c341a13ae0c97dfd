#pragma once
// Conversion of Python array arguments to Eigen with checked shapes and finite values.
// Every failure raises ValueError naming the argument, the expected shape and what was given.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <Eigen/Core>
#include <cmath>
#include <sstream>
#include <string>

namespace lbmpc::bindings {

namespace py = pybind11;

/// Shape of a numpy array as "(a, b)" for error messages.
inline std::string shape_string(const py::array& a) {
  std::ostringstream s;
  s << "(";
  for (py::ssize_t d = 0; d < a.ndim(); ++d) s << (d ? ", " : "") << a.shape(d);
  s << (a.ndim() == 1 ? ",)" : ")");
  return s.str();
}

using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

/// Any array-like as a C-contiguous float64 numpy array, or ValueError naming `name`.
inline DoubleArray to_double_array(const py::handle& obj, const char* name) {
  if (obj.is_none()) throw py::value_error(std::string(name) + ": expected a float array, got None");
  DoubleArray a;
  try {
    a = DoubleArray::ensure(obj);
  } catch (const py::error_already_set&) {
    a = DoubleArray();
  }
  if (!a) {
    PyErr_Clear();
    throw py::value_error(std::string(name) + ": expected an array of floats, got " +
                          std::string(py::str(py::type::of(obj).attr("__name__"))));
  }
  return a;
}

inline void require_finite(const double* data, py::ssize_t n, const char* name) {
  for (py::ssize_t k = 0; k < n; ++k) {
    if (!std::isfinite(data[k])) {
      std::ostringstream s;
      s << name << ": expected finite values, got " << data[k] << " at flat index " << k;
      throw py::value_error(s.str());
    }
  }
}

/// A vector of length n (n < 0: any length >= 1), finite.
inline Eigen::VectorXd to_vector(const py::handle& obj, const char* name, Eigen::Index n) {
  DoubleArray a = to_double_array(obj, name);
  if (a.ndim() != 1 || (n >= 0 && a.shape(0) != n) || (n < 0 && a.shape(0) < 1)) {
    std::ostringstream s;
    s << name << ": expected shape (" << (n >= 0 ? std::to_string(n) : std::string("n")) << ",), got "
      << shape_string(a);
    throw py::value_error(s.str());
  }
  require_finite(a.data(), a.size(), name);
  return Eigen::Map<const Eigen::VectorXd>(a.data(), a.shape(0));
}

/// A per-joint pair from a number (both joints) or a length-2 array.
inline Eigen::Vector2d joint_pair(const py::handle& value, const char* name) {
  if (py::isinstance<py::float_>(value) || py::isinstance<py::int_>(value)) {
    return Eigen::Vector2d::Constant(value.cast<double>());
  }
  return to_vector(value, name, 2);
}

/// A (rows, cols) matrix (a negative size means any), finite.
inline Eigen::MatrixXd to_matrix(const py::handle& obj, const char* name, Eigen::Index rows, Eigen::Index cols) {
  DoubleArray a = to_double_array(obj, name);
  const bool ok = a.ndim() == 2 && (rows < 0 || a.shape(0) == rows) && (cols < 0 || a.shape(1) == cols) &&
                  a.shape(0) >= 1 && a.shape(1) >= 1;
  if (!ok) {
    std::ostringstream s;
    s << name << ": expected shape (" << (rows >= 0 ? std::to_string(rows) : std::string("n")) << ", "
      << (cols >= 0 ? std::to_string(cols) : std::string("m")) << "), got " << shape_string(a);
    throw py::value_error(s.str());
  }
  require_finite(a.data(), a.size(), name);
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  return Eigen::Map<const RowMajor>(a.data(), a.shape(0), a.shape(1));
}

}  // namespace lbmpc::bindings
