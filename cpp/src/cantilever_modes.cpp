#include "lbmpc/cantilever_modes.hpp"

#include <array>
#include <cmath>
#include <stdexcept>
#include <string>

namespace lbmpc {

double tip_mass_frequency_function(double beta, double mass_ratio) {
  const double tanh_b = std::tanh(beta);
  return 1.0 / std::cosh(beta) + std::cos(beta) + mass_ratio * beta * (std::cos(beta) * tanh_b - std::sin(beta));
}

Eigen::VectorXd tip_mass_frequency_roots(double mass_ratio, int n) {
  if (n < 1) throw std::invalid_argument("tip_mass_frequency_roots: n must be >= 1, got " + std::to_string(n));
  if (!(mass_ratio >= 0.0) || !std::isfinite(mass_ratio))
    throw std::invalid_argument("tip_mass_frequency_roots: mass_ratio must be finite and >= 0, got " +
                                std::to_string(mass_ratio));
  // Consecutive roots are about pi apart; a scan at 0.01 brackets each one, bisection then refines it.
  Eigen::VectorXd roots(n);
  const double scan_step = 0.01;
  double lo = 1e-6;
  double f_lo = tip_mass_frequency_function(lo, mass_ratio);
  for (int found = 0; found < n;) {
    const double hi = lo + scan_step;
    const double f_hi = tip_mass_frequency_function(hi, mass_ratio);
    if ((f_lo < 0.0) != (f_hi < 0.0)) {
      double a = lo, b = hi, f_a = f_lo;
      for (int it = 0; it < 200 && b - a > 4e-16 * b; ++it) {
        const double mid = 0.5 * (a + b);
        const double f_mid = tip_mass_frequency_function(mid, mass_ratio);
        if ((f_mid < 0.0) == (f_a < 0.0)) {
          a = mid;
          f_a = f_mid;
        } else {
          b = mid;
        }
      }
      roots[found++] = 0.5 * (a + b);
    }
    lo = hi;
    f_lo = f_hi;
  }
  return roots;
}

CantileverModes::CantileverModes(double length, double mass_ratio, int n_modes)
    : length_(length), beta_(tip_mass_frequency_roots(mass_ratio, n_modes)) {
  sigma_.resize(n_modes);
  one_minus_sigma_.resize(n_modes);
  scale_.setOnes(n_modes);
  for (int i = 0; i < n_modes; ++i) {
    const double B = beta_[i];
    const double denominator = std::sinh(B) + std::sin(B);
    sigma_[i] = (std::cosh(B) + std::cos(B)) / denominator;
    one_minus_sigma_[i] = (-std::exp(-B) + std::sin(B) - std::cos(B)) / denominator;
    scale_[i] = 1.0 / shape(i, length_);
  }
}

// cosh(x) - sigma sinh(x) = exp(-x) + (1 - sigma) sinh(x), free of cancellation when sigma is close to 1.
double CantileverModes::shape(int i, double s) const {
  const double x = beta_[i] * s / length_;
  return scale_[i] * (std::exp(-x) + one_minus_sigma_[i] * std::sinh(x) - std::cos(x) + sigma_[i] * std::sin(x));
}

double CantileverModes::curvature(int i, double s) const {
  const double b = beta_[i] / length_;
  const double x = b * s;
  return scale_[i] * b * b *
         (std::exp(-x) + one_minus_sigma_[i] * std::sinh(x) + std::cos(x) - sigma_[i] * std::sin(x));
}

namespace {

constexpr int kGaussPoints = 16;
constexpr int kPanels = 8;

/// Gauss-Legendre nodes and weights on [-1, 1] by Newton's method on the Legendre recurrence.
struct GaussLegendreRule {
  std::array<double, kGaussPoints> node{};
  std::array<double, kGaussPoints> weight{};
  GaussLegendreRule() {
    const double pi = 3.14159265358979323846;
    for (int k = 0; k < kGaussPoints; ++k) {
      double x = std::cos(pi * (k + 0.75) / (kGaussPoints + 0.5));
      double derivative = 1.0;
      for (int it = 0; it < 100; ++it) {
        double p_prev = 1.0, p = x;
        for (int order = 2; order <= kGaussPoints; ++order) {
          const double p_next = ((2.0 * order - 1.0) * x * p - (order - 1.0) * p_prev) / order;
          p_prev = p;
          p = p_next;
        }
        derivative = kGaussPoints * (x * p - p_prev) / (x * x - 1.0);
        const double dx = p / derivative;
        x -= dx;
        if (std::abs(dx) < 1e-16) break;
      }
      node[k] = x;
      weight[k] = 2.0 / ((1.0 - x * x) * derivative * derivative);
    }
  }
};

}  // namespace

BeamModalIntegrals beam_modal_integrals(const CantileverModes& modes, double rhoA, double EI, double tip_mass) {
  const int n = modes.size();
  const double L = modes.length();
  BeamModalIntegrals out;
  out.mass = rhoA * L + tip_mass;
  out.first_moment = rhoA * L * L / 2.0 + tip_mass * L;
  out.second_moment = rhoA * L * L * L / 3.0 + tip_mass * L * L;
  out.mass_shape.setZero(n);
  out.moment_shape.setZero(n);
  out.modal_mass.setZero(n, n);
  out.modal_stiffness.setZero(n, n);

  static const GaussLegendreRule rule;
  const double panel = L / kPanels;
  Eigen::VectorXd shape(n), curvature(n);
  for (int p = 0; p < kPanels; ++p) {
    for (int k = 0; k < kGaussPoints; ++k) {
      const double s = panel * (p + 0.5 * (rule.node[k] + 1.0));
      const double w = 0.5 * panel * rule.weight[k];
      for (int i = 0; i < n; ++i) {
        shape[i] = modes.shape(i, s);
        curvature[i] = modes.curvature(i, s);
      }
      out.mass_shape += (w * rhoA) * shape;
      out.moment_shape += (w * rhoA * s) * shape;
      out.modal_mass += (w * rhoA) * shape * shape.transpose();
      out.modal_stiffness += (w * EI) * curvature * curvature.transpose();
    }
  }
  // The tip mass sits where every phi_i = 1.
  for (int i = 0; i < n; ++i) shape[i] = modes.shape(i, L);
  out.mass_shape += tip_mass * shape;
  out.moment_shape += tip_mass * L * shape;
  out.modal_mass += tip_mass * shape * shape.transpose();
  out.modal_mass = (0.5 * (out.modal_mass + out.modal_mass.transpose())).eval();
  out.modal_stiffness = (0.5 * (out.modal_stiffness + out.modal_stiffness.transpose())).eval();
  return out;
}

}  // namespace lbmpc
