#include "lbmpc/arm_params.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iterator>
#include <random>
#include <sstream>
#include <stdexcept>

namespace lbmpc {

namespace {

void require_positive(const char* name, double value) {
  if (!(value > 0.0) || !std::isfinite(value)) {
    std::ostringstream s;
    s.precision(17);
    s << "ArmParams." << name << ": expected a finite value > 0, got " << value;
    throw std::invalid_argument(s.str());
  }
}

void require_nonnegative(const char* name, double value) {
  if (!(value >= 0.0) || !std::isfinite(value)) {
    std::ostringstream s;
    s.precision(17);
    s << "ArmParams." << name << ": expected a finite value >= 0, got " << value;
    throw std::invalid_argument(s.str());
  }
}

void require_finite(const char* name, double value) {
  if (!std::isfinite(value)) {
    std::ostringstream s;
    s << "ArmParams." << name << ": expected a finite value, got " << value;
    throw std::invalid_argument(s.str());
  }
}

}  // namespace

bool ArmParams::has_friction() const {
  return viscous_1 != 0.0 || viscous_2 != 0.0 || coulomb_1 != 0.0 || coulomb_2 != 0.0 || stribeck_1 != 0.0 ||
         stribeck_2 != 0.0;
}

bool ArmParams::has_gravity() const { return gravity_x != 0.0 || gravity_y != 0.0; }

bool ArmParams::has_actuator_lag() const { return actuator_lag_1 != 0.0 || actuator_lag_2 != 0.0; }

int ArmParams::n_actuator_states() const { return (has_actuator_lag() ? 2 : 0) + 2 * input_delay; }

void ArmParams::validate() const {
  require_positive("L1", L1);
  require_positive("m_L1", m_L1);
  require_positive("J_L1", J_L1);
  require_positive("I_h", I_h);
  require_positive("rhoA", rhoA);
  require_positive("EI", EI);
  require_positive("M_j", M_j);
  require_positive("I_j", I_j);
  require_positive("L2", L2);
  require_positive("m_L2", m_L2);
  if (n_modes < 1 || n_modes > 4)
    throw std::invalid_argument("ArmParams.n_modes: expected an integer in 1..4, got " + std::to_string(n_modes));
  require_nonnegative("damping_ratio", damping_ratio);
  require_nonnegative("viscous_1", viscous_1);
  require_nonnegative("viscous_2", viscous_2);
  require_nonnegative("coulomb_1", coulomb_1);
  require_nonnegative("coulomb_2", coulomb_2);
  require_nonnegative("stribeck_1", stribeck_1);
  require_nonnegative("stribeck_2", stribeck_2);
  require_positive("stribeck_velocity", stribeck_velocity);
  require_positive("friction_smoothing", friction_smoothing);
  require_finite("gravity_x", gravity_x);
  require_finite("gravity_y", gravity_y);
  require_nonnegative("c_L1", c_L1);
  require_nonnegative("actuator_lag_1", actuator_lag_1);
  require_nonnegative("actuator_lag_2", actuator_lag_2);
  if (input_delay < 0 || input_delay > kMaxInputDelay) {
    throw std::invalid_argument("ArmParams.input_delay: expected an integer in 0.." + std::to_string(kMaxInputDelay) +
                                " [samples], got " + std::to_string(input_delay));
  }
}

ArmParams ArmParams::perturbed(double level, std::uint64_t seed) const {
  if (!(level >= 0.0 && level < 1.0)) {
    std::ostringstream s;
    s << "perturbed: level must be in [0, 1), got " << level;
    throw std::invalid_argument(s.str());
  }
  // The sign is the top bit of the raw engine output: the same on every standard library.
  std::mt19937_64 engine(seed);
  ArmParams out = *this;
  for (double* value : {&out.m_L1, &out.J_L1, &out.I_h, &out.rhoA, &out.EI, &out.M_j, &out.I_j, &out.m_L2}) {
    const double sign = (engine() >> 63) ? 1.0 : -1.0;
    *value *= 1.0 + level * sign;
  }
  return out;
}

std::string ArmParams::fingerprint() const {
  std::uint64_t hash = 14695981039346656037ULL;
  const auto mix = [&hash](std::uint64_t word) {
    for (int byte = 0; byte < 8; ++byte) {
      hash ^= (word >> (8 * byte)) & 0xffU;
      hash *= 1099511628211ULL;
    }
  };
  const auto mix_value = [&mix](double value) {
    std::uint64_t bits = 0;
    std::memcpy(&bits, &value, sizeof bits);
    mix(bits);
  };
  for (double value : {L1, m_L1, J_L1, I_h, rhoA, EI, M_j, I_j, L2, m_L2, damping_ratio}) mix_value(value);
  mix(static_cast<std::uint64_t>(n_modes));
  const ArmParams defaults;
  const double effects[] = {viscous_1,         viscous_2,          coulomb_1, coulomb_2, stribeck_1, stribeck_2,
                            stribeck_velocity, friction_smoothing, gravity_x, gravity_y, c_L1};
  const double default_effects[] = {defaults.viscous_1,         defaults.viscous_2,          defaults.coulomb_1,
                                    defaults.coulomb_2,         defaults.stribeck_1,         defaults.stribeck_2,
                                    defaults.stribeck_velocity, defaults.friction_smoothing, defaults.gravity_x,
                                    defaults.gravity_y,         defaults.c_L1};
  if (!std::equal(std::begin(effects), std::end(effects), std::begin(default_effects)))
    for (double value : effects) mix_value(value);
  if (actuator_lag_1 != defaults.actuator_lag_1 || actuator_lag_2 != defaults.actuator_lag_2 ||
      input_delay != defaults.input_delay) {
    mix_value(actuator_lag_1);
    mix_value(actuator_lag_2);
    mix(static_cast<std::uint64_t>(input_delay));
  }
  char text[17];
  std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(hash));
  return text;
}

}  // namespace lbmpc
