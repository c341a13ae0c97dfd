// Rigid inverse kinematics: round trip through the forward kinematics and the choice of the elbow branch.
#include <gtest/gtest.h>

#include <cmath>

#include "lbmpc/inverse_kinematics.hpp"

namespace {

using lbmpc::rigid_forward_kinematics;
using lbmpc::rigid_inverse_kinematics;

TEST(InverseKinematics, RoundTripsThroughForwardKinematics) {
  const double L1 = 0.3, L2 = 1.7;
  for (double r : {1.45, 1.7, 1.99}) {
    for (double a = -3.0; a < 3.0; a += 0.7) {
      const Eigen::Vector2d tip(r * std::cos(a), r * std::sin(a));
      for (double near_elbow : {0.5, -0.5}) {
        const Eigen::Vector2d angles = rigid_inverse_kinematics(L1, L2, tip, Eigen::Vector2d(a, near_elbow));
        EXPECT_LE((rigid_forward_kinematics(L1, L2, angles) - tip).norm(), 1e-12);
        EXPECT_GT(angles(1) * near_elbow, 0.0) << "branch nearest to the given elbow angle";
      }
    }
  }
}

TEST(InverseKinematics, UnwrapsTheShoulderNearTheGivenAngle) {
  const double L1 = 0.3, L2 = 1.7;
  const Eigen::Vector2d tip(-1.8, 0.01);
  // Elbow up (about +1.31 rad) puts the shoulder at about 1.98 rad; near -4 it must come out as 1.98 - 2 pi.
  const Eigen::Vector2d angles = rigid_inverse_kinematics(L1, L2, tip, Eigen::Vector2d(-4.0, 1.0));
  EXPECT_GT(angles(1), 1.0);
  EXPECT_LE(std::abs(angles(0) + 4.0), 3.14159265358979);
  EXPECT_LT(angles(0), -4.0);
  EXPECT_LE((rigid_forward_kinematics(L1, L2, angles) - tip).norm(), 1e-12);
}

TEST(InverseKinematics, MapsUnreachableTipsToTheNearestRadius) {
  const double L1 = 0.3, L2 = 1.7;
  const Eigen::Vector2d angles = rigid_inverse_kinematics(L1, L2, Eigen::Vector2d(0.0, 2.5), Eigen::Vector2d(1.5, 0.0));
  EXPECT_NEAR(angles(1), 0.0, 1e-12);
  EXPECT_LE((rigid_forward_kinematics(L1, L2, angles) - Eigen::Vector2d(0.0, 2.0)).norm(), 1e-12);
}

}  // namespace
