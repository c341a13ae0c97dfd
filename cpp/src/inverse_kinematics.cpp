#include "lbmpc/inverse_kinematics.hpp"

#include <algorithm>
#include <cmath>

namespace lbmpc {

namespace {
constexpr double kTwoPi = 6.283185307179586;

double nearest_equivalent_angle(double angle, double target) {
  return angle + kTwoPi * std::round((target - angle) / kTwoPi);
}
}  // namespace

Eigen::Vector2d rigid_forward_kinematics(double L1, double L2, const Eigen::Vector2d& angles) {
  const double a1 = angles(0), a12 = angles(0) + angles(1);
  return {L1 * std::cos(a1) + L2 * std::cos(a12), L1 * std::sin(a1) + L2 * std::sin(a12)};
}

Eigen::Vector2d rigid_inverse_kinematics(double L1, double L2, const Eigen::Vector2d& tip, const Eigen::Vector2d& near) {
  const double radius = tip.norm();
  const double cos_elbow =
      std::clamp((radius * radius - L1 * L1 - L2 * L2) / (2.0 * L1 * L2), -1.0, 1.0);
  const double elbow = std::acos(cos_elbow);
  const double direction = radius > 0.0 ? std::atan2(tip(1), tip(0)) : near(0);
  Eigen::Vector2d best = Eigen::Vector2d::Zero();
  double best_distance = INFINITY;
  for (const double branch : {elbow, -elbow}) {
    const double shoulder = direction - std::atan2(L2 * std::sin(branch), L1 + L2 * std::cos(branch));
    const Eigen::Vector2d candidate(nearest_equivalent_angle(shoulder, near(0)), nearest_equivalent_angle(branch, near(1)));
    const double distance = (candidate - near).squaredNorm();
    if (distance < best_distance) {
      best_distance = distance;
      best = candidate;
    }
  }
  return best;
}

}  // namespace lbmpc
