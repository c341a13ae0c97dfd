// Soak: many closed-loop controller steps, to show that nothing drifts over a long run.
//   soak [--steps N (default 1000000)] [--episode-steps E (1000)] [--blocks B (10)] [--hidden H (32)]
//        [--output-scale S (1e-4)] [--noise-variance V (0.2)] [--seed K (0)]
// Two controllers, nominal MPC and LB-MPC with a random 2-layer LSTM of hidden H (Lstm::random, outputs scaled by
// S so that the random residual perturbs the prediction without derailing the task), each run N / 2 steps on the
// actual plant (the nominal arm with every inertial and stiffness parameter off by 20 %, seed K) with Gaussian
// torque noise of variance V [N^2 m^2] added to every applied input, tracking the default 20 s circle. Every E steps
// the episode ends: the plant restarts at rest and the controller is reset. The N steps are cut into B blocks;
// every block replays the same episodes (the noise of episode e is drawn from seed (K, e)), so that the inputs of
// every block can be compared with those of the second one (not the first: reset() restores the controller's plan
// and history but not OSQP's warm start, so the first block, which starts from a fresh solver, differs from the
// others by up to the solver's tolerance; from the second block on every block starts after the same episode).
// Checked at every step: the applied input within |u| <= u_max and |u - u_prev| <= du_max (to 1e-12 N m of rounding
// in the difference), a finite plant state. Reported: resident memory (/proc/self/statm) at the start and after
// every block, fallbacks per block, the largest input difference of each block from the second, wall time. JSON on
// stdout, progress on stderr. Exit status 1 if an input left its bounds, a state was not finite, the resident
// memory grew by more than 1 MiB after the first block, or the fallbacks per block drifted (any block with more
// than the first block's count plus 1 % of its steps).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "lbmpc/arm.hpp"
#include "lbmpc/controller.hpp"
#include "lbmpc/lstm.hpp"

namespace {

constexpr double kPi = 3.141592653589793;
constexpr double kDuTolerance = 1e-12;          // rounding of u - u_prev [N m]
constexpr long kRssGrowthLimitKib = 1024;       // after the first block

/// Resident set size of this process [KiB].
long resident_kib() {
  std::ifstream statm("/proc/self/statm");
  long size_pages = 0, resident_pages = 0;
  statm >> size_pages >> resident_pages;
  return resident_pages * (sysconf(_SC_PAGESIZE) / 1024);
}

/// The default 20 s circle of the tip (lbmpc.reference.circle_reference), `samples` samples, the end point held.
Eigen::MatrixXd default_circle(int samples, double dt) {
  const double duration = 20.0, radius = 0.2;
  Eigen::MatrixXd ref(samples, 2);
  for (int k = 0; k < samples; ++k) {
    const double tau = std::min(1.0, k * dt / duration);
    const double angle = 2.0 * kPi * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    ref(k, 0) = 2.0 - radius + radius * std::cos(angle);
    ref(k, 1) = radius * std::sin(angle);
  }
  return ref;
}

struct Options {
  long steps = 1000000;
  int episode_steps = 1000;
  int blocks = 10;
  int hidden = 32;
  double output_scale = 1e-4;
  double noise_variance = 0.2;
  std::uint64_t seed = 0;
};

/// What one controller did in one block.
struct BlockResult {
  long steps = 0, fallbacks = 0, bound_violations = 0, non_finite_states = 0;
  double max_abs_u = 0.0, max_abs_du = 0.0;  // [N m]
  double seconds = 0.0;                      // wall time of its steps
  double squared_tip_error = 0.0;            // sum over the steps [m^2]
  double max_input_difference = 0.0;        // largest |u - u of the same step in the second block| [N m]
};

/// The inputs (2 x steps) of one episode: written to `record` if not null, compared with `compare` if not null.
struct EpisodeInputs {
  Eigen::MatrixXd* record = nullptr;
  const Eigen::MatrixXd* compare = nullptr;
  Eigen::Index offset = 0;  // first column of this episode
};

/// One episode of `steps` steps from rest; adds to `result`.
void run_episode(lbmpc::Controller& controller, const lbmpc::FlexibleArm& plant, lbmpc::ArmWorkspace& ws,
                 const Eigen::MatrixXd& reference, int steps, double noise_variance, std::uint64_t noise_seed,
                 const EpisodeInputs& inputs, BlockResult& result) {
  const lbmpc::MpcSettings& s = controller.settings();
  const int horizon = s.horizon;
  std::mt19937_64 rng(noise_seed);
  std::normal_distribution<double> noise(0.0, std::sqrt(noise_variance));
  Eigen::VectorXd x = Eigen::VectorXd::Zero(plant.nx()), x_next(plant.nx());
  Eigen::Vector2d u_prev = Eigen::Vector2d::Zero(), torque, tip;
  controller.reset(x, u_prev);
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < steps; ++k) {
    const Eigen::Vector2d& u = controller.step(x, reference.middleRows(k + 1, horizon));
    const Eigen::Vector2d du = u - u_prev;
    const bool within = (u.array().abs() <= s.u_max.array()).all() &&
                        (du.array().abs() <= s.du_max.array() + kDuTolerance).all();
    result.bound_violations += within ? 0 : 1;
    result.fallbacks += controller.info().fallback ? 1 : 0;
    result.max_abs_u = std::max(result.max_abs_u, u.cwiseAbs().maxCoeff());
    result.max_abs_du = std::max(result.max_abs_du, du.cwiseAbs().maxCoeff());
    if (inputs.record != nullptr) inputs.record->col(inputs.offset + k) = u;
    if (inputs.compare != nullptr) {
      const double difference = (u - inputs.compare->col(inputs.offset + k)).cwiseAbs().maxCoeff();
      result.max_input_difference = std::max(result.max_input_difference, difference);
    }
    u_prev = u;
    torque = u + Eigen::Vector2d(noise(rng), noise(rng));
    plant.step_into(x, torque, s.dt, 1, x_next, ws);
    if (!x_next.allFinite()) {  // count it and end the episode: the loop cannot go on from there
      ++result.non_finite_states;
      result.steps += k + 1;
      break;
    }
    x.swap(x_next);
    plant.tip_position_into(x, tip);
    result.squared_tip_error += (tip - reference.row(k + 1).transpose()).squaredNorm();
    if (k + 1 == steps) result.steps += steps;
  }
  result.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

bool parse(int argc, char** argv, Options& o) {
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (i + 1 >= argc) return false;
    const char* value = argv[++i];
    char* end = nullptr;
    if (arg == "--steps") o.steps = std::strtol(value, &end, 10);
    else if (arg == "--episode-steps") o.episode_steps = static_cast<int>(std::strtol(value, &end, 10));
    else if (arg == "--blocks") o.blocks = static_cast<int>(std::strtol(value, &end, 10));
    else if (arg == "--hidden") o.hidden = static_cast<int>(std::strtol(value, &end, 10));
    else if (arg == "--output-scale") o.output_scale = std::strtod(value, &end);
    else if (arg == "--noise-variance") o.noise_variance = std::strtod(value, &end);
    else if (arg == "--seed") o.seed = std::strtoull(value, &end, 10);
    else return false;
    if (end == value || *end != '\0') return false;
  }
  return o.steps >= 2 && o.episode_steps >= 1 && o.blocks >= 1 && o.noise_variance >= 0.0 &&
         o.output_scale > 0.0 && o.steps % (2L * o.blocks * o.episode_steps) == 0;
}

void print_blocks(const char* name, const std::vector<BlockResult>& blocks, bool last) {
  long steps = 0, fallbacks = 0, violations = 0, non_finite = 0;
  double seconds = 0.0, max_u = 0.0, max_du = 0.0, squared_tip_error = 0.0;
  std::printf("    \"%s\": {\"fallbacks_per_block\": [", name);
  for (std::size_t b = 0; b < blocks.size(); ++b) std::printf("%s%ld", b == 0 ? "" : ", ", blocks[b].fallbacks);
  std::printf("],\n      \"max_input_difference_from_second_block_per_block\": [");
  for (std::size_t b = 0; b < blocks.size(); ++b) {
    const BlockResult& r = blocks[b];
    std::printf("%s%.3g", b == 0 ? "" : ", ", r.max_input_difference);
    steps += r.steps;
    fallbacks += r.fallbacks;
    violations += r.bound_violations;
    non_finite += r.non_finite_states;
    seconds += r.seconds;
    squared_tip_error += r.squared_tip_error;
    max_u = std::max(max_u, r.max_abs_u);
    max_du = std::max(max_du, r.max_abs_du);
  }
  std::printf("],\n      \"steps\": %ld, \"fallbacks\": %ld, \"bound_violations\": %ld, "
              "\"steps_within_bounds_percent\": %.6f, \"non_finite_states\": %ld,\n",
              steps, fallbacks, violations, 100.0 * (steps - violations) / std::max(1L, steps), non_finite);
  std::printf("      \"max_abs_u\": %.6f, \"max_abs_du\": %.6f, \"tip_rmse_mm\": %.3f, \"mean_step_us\": %.1f}%s\n",
              max_u, max_du, 1e3 * std::sqrt(squared_tip_error / std::max(1L, steps)),
              1e6 * seconds / std::max(1L, steps), last ? "" : ",");
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  if (!parse(argc, argv, o)) {
    std::fprintf(stderr,
                 "usage: soak [--steps N] [--episode-steps E] [--blocks B] [--hidden H] [--output-scale S] "
                 "[--noise-variance V] [--seed K]\n  N >= 2 a multiple of 2 * B * E; E, B >= 1; H in 8..1024; "
                 "S > 0; V >= 0\n");
    return 2;
  }
  const auto wall_start = std::chrono::steady_clock::now();
  const lbmpc::ArmParams nominal_params;
  const lbmpc::FlexibleArm nominal(nominal_params), plant(nominal_params.perturbed(0.2, o.seed));
  const lbmpc::MpcSettings settings;  // H = 20, dt = 0.01 s, |u| <= 20 N m, |du| <= 1 N m
  lbmpc::LstmMetadata meta;
  meta.feature_set = "paper";
  meta.nx = nominal.nx();
  meta.window = 5;
  meta.hidden = o.hidden;
  meta.layers = 2;
  meta.dt = settings.dt;
  meta.nominal_fingerprint = nominal_params.fingerprint();
  std::unique_ptr<lbmpc::Controller> controllers[2];
  try {
    controllers[0] = std::make_unique<lbmpc::Controller>(nominal, settings);
    controllers[1] = std::make_unique<lbmpc::Controller>(nominal, settings,
                                                         lbmpc::Lstm::random(meta, o.seed + 1, o.output_scale));
  } catch (const std::exception& e) {
    std::fprintf(stderr, "soak: %s\n", e.what());
    return 2;
  }
  lbmpc::ArmWorkspace ws(plant);
  const Eigen::MatrixXd reference = default_circle(o.episode_steps + settings.horizon + 1, settings.dt);
  const int episodes_per_block = static_cast<int>(o.steps / (2L * o.blocks * o.episode_steps));

  std::vector<BlockResult> results[2];
  // Per controller, the inputs of the first and of the second block (2 x steps per block).
  const Eigen::Index block_steps = static_cast<Eigen::Index>(o.episode_steps) * episodes_per_block;
  // Zero-filled: the pages are touched now, so that the resident memory after the first block does not grow when
  // the second block first writes them.
  Eigen::MatrixXd first_block[2] = {Eigen::MatrixXd::Zero(2, block_steps), Eigen::MatrixXd::Zero(2, block_steps)};
  Eigen::MatrixXd second_block[2] = {Eigen::MatrixXd::Zero(2, block_steps), Eigen::MatrixXd::Zero(2, block_steps)};
  std::vector<long> rss_kib{resident_kib()};
  for (int b = 0; b < o.blocks; ++b) {
    for (int c = 0; c < 2; ++c) results[c].emplace_back();
    for (int e = 0; e < episodes_per_block; ++e) {
      for (int c = 0; c < 2; ++c) {
        run_episode(*controllers[c], plant, ws, reference, o.episode_steps, o.noise_variance,
                    o.seed * 1000003ull + static_cast<std::uint64_t>(e),
                    {b == 0 ? &first_block[c] : b == 1 ? &second_block[c] : nullptr,
                     b == 0 ? nullptr : b == 1 ? &first_block[c] : &second_block[c],
                     static_cast<Eigen::Index>(e) * o.episode_steps},
                    results[c].back());
      }
    }
    rss_kib.push_back(resident_kib());
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
    std::fprintf(stderr, "soak: block %d/%d done, %ld steps, %.0f s elapsed, about %.0f s left, RSS %ld KiB\n",
                 b + 1, o.blocks, 2L * (b + 1) * episodes_per_block * o.episode_steps, elapsed,
                 elapsed * (o.blocks - b - 1) / (b + 1), rss_kib.back());
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();

  if (o.blocks > 1) {  // the first block against the second is the second against the first
    for (auto& blocks : results) std::swap(blocks[0].max_input_difference, blocks[1].max_input_difference);
  }
  bool ok = rss_kib.back() - rss_kib[1] <= kRssGrowthLimitKib;
  for (const auto& blocks : results) {
    for (const BlockResult& r : blocks) {
      ok = ok && r.bound_violations == 0 && r.non_finite_states == 0 &&
           r.fallbacks <= blocks[0].fallbacks + blocks[0].steps / 100;
    }
  }
  std::printf("{\n  \"steps\": %ld, \"episode_steps\": %d, \"blocks\": %d, \"episodes_per_block_per_controller\": %d,\n",
              o.steps, o.episode_steps, o.blocks, episodes_per_block);
  std::printf("  \"plant\": \"ArmParams().perturbed(0.2, %llu), torque noise variance %g\", \"lstm\": \"random 2 x %d, "
              "output_scale %g\",\n",
              static_cast<unsigned long long>(o.seed), o.noise_variance, o.hidden, o.output_scale);
  std::printf("  \"rss_kib_start\": %ld, \"rss_kib_after_first_block\": %ld, \"rss_kib_end\": %ld, "
              "\"rss_kib_per_block\": [",
              rss_kib.front(), rss_kib[1], rss_kib.back());
  for (std::size_t i = 1; i < rss_kib.size(); ++i) std::printf("%s%ld", i == 1 ? "" : ", ", rss_kib[i]);
  std::printf("],\n  \"controllers\": {\n");
  print_blocks("nominal", results[0], false);
  print_blocks("lbmpc", results[1], true);
  std::printf("  },\n  \"wall_seconds\": %.1f, \"passed\": %s\n}\n", wall, ok ? "true" : "false");
  return ok ? 0 : 1;
}
