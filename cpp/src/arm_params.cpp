#include "lbmpc/arm_params.hpp"

#include <cmath>
#include <cstdio>
#include <cstring>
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

}  // namespace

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
  if (!(damping_ratio >= 0.0) || !std::isfinite(damping_ratio)) {
    std::ostringstream s;
    s << "ArmParams.damping_ratio: expected a finite value >= 0, got " << damping_ratio;
    throw std::invalid_argument(s.str());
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
  for (double value : {L1, m_L1, J_L1, I_h, rhoA, EI, M_j, I_j, L2, m_L2, damping_ratio}) {
    std::uint64_t bits = 0;
    std::memcpy(&bits, &value, sizeof bits);
    mix(bits);
  }
  mix(static_cast<std::uint64_t>(n_modes));
  char text[17];
  std::snprintf(text, sizeof text, "%016llx", static_cast<unsigned long long>(hash));
  return text;
}

}  // namespace lbmpc
