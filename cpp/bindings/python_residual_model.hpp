#pragma once
// A residual model written in Python, seen by the C++ controller as a ResidualModel. For experiments and tests (a
// user's own model, an exact residual, a recorder): every prediction takes the GIL and calls Python, so it is
// neither allocation-free nor real-time. Binding glue only: the contract is lbmpc/residual_model.hpp.
#include <pybind11/pybind11.h>

#include <memory>

#include "lbmpc/residual_model.hpp"

namespace lbmpc::bindings {

/// Wraps a Python object with the attributes feature_set (str), window (int), nx (int), dt (float [s]),
/// nominal_fingerprint (str), a method predict(window: (p, n_in) array) -> (nx,) array, and optionally
/// row_jacobian(window) -> (d_x (nx, nx), d_u (nx, nu)). The object is checked at construction (ValueError naming
/// the attribute) and every returned array's shape at each call.
class PythonResidualModel : public ResidualModel {
 public:
  PythonResidualModel(pybind11::object model, int nu);
  ~PythonResidualModel() override;
  const ResidualModelInfo& info() const override { return info_; }
  void predict_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::VectorXd> out) override;
  bool has_row_jacobian() const override { return has_row_jacobian_; }
  void row_jacobian_into(const Eigen::Ref<const Eigen::MatrixXd>& window, Eigen::Ref<Eigen::MatrixXd> d_x,
                         Eigen::Ref<Eigen::MatrixXd> d_u) override;

 private:
  pybind11::object model_;
  ResidualModelInfo info_;
  int nu_;
  bool has_row_jacobian_ = false;
};

/// The C++ residual model for a Python argument `name`: an lbmpc.Lstm (copied) or a Python object with the
/// attributes above (wrapped); TypeError naming `name` for anything else (None included).
std::unique_ptr<ResidualModel> residual_model_from_python(const pybind11::handle& object, int nu, const char* name);

}  // namespace lbmpc::bindings
