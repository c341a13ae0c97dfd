// The program of issue 12 that crashed: a consumer of the installed package compiled with plain
// `g++ -std=c++17 -O1` (no -march) against liblbmpc_core.a, which is built with -march=native. `make test-install`
// compiles it three ways: without Eigen's alignment definitions (must fail to compile with lbmpc/eigen_abi.hpp's
// message, not crash at run time), and with them both without and with -march=native (must run and print the
// same inputs). Not part of ctest: it needs the installed package.
#include <cstdio>

#include "lbmpc/controller.hpp"

int main() {
  const lbmpc::FlexibleArm arm{lbmpc::ArmParams{}};
  const lbmpc::MpcSettings settings;
  lbmpc::Controller controller(arm, settings);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(arm.nx());
  controller.reset(x, Eigen::Vector2d::Zero());
  Eigen::MatrixXd ref(settings.horizon, 2);
  for (int l = 0; l < settings.horizon; ++l) ref.row(l) << 2.0 - 0.001 * l, 0.01 * l;
  for (int k = 0; k < 50; ++k) {
    const Eigen::Vector2d u = controller.step(x, ref);
    std::printf("%.17g %.17g\n", u(0), u(1));
    x = arm.step(x, u, settings.dt);
  }
  return x.allFinite() ? 0 : 1;
}
