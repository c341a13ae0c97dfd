#pragma once
#include "lbmpc/eigen_abi.hpp"
#include <Eigen/Core>

namespace lbmpc {

/// Rigid two-link inverse kinematics of the tip p = L1 e(theta1) + L2 e(theta1 + theta2), e(a) = (cos a, sin a).
/// Returns (theta1, theta2) [rad] of the elbow branch nearest to `near` (theta1 shifted by the multiple of 2 pi
/// nearest to near(0)). A tip outside the reachable annulus |L1 - L2| <= |p| <= L1 + L2 is mapped to the nearest
/// reachable radius (same direction). L1, L2 > 0 [m]; tip [m].
Eigen::Vector2d rigid_inverse_kinematics(double L1, double L2, const Eigen::Vector2d& tip, const Eigen::Vector2d& near);

/// Rigid two-link forward kinematics: the tip [m] of the joint angles (theta1, theta2) [rad].
Eigen::Vector2d rigid_forward_kinematics(double L1, double L2, const Eigen::Vector2d& angles);

}  // namespace lbmpc
