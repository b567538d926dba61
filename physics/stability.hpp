#pragma once
// Measured largest stable time step per contact law, as a fraction of the Rayleigh step dt_R
// (docs/stability.md). Measurement: DISABLED_StabilityScan.LargestStableDtFractionPerLaw in
// tests/test_stability.cpp, measured 2026-12-12 for issue 5 and again on the engine of df8185b
// (same minima). Per law and material
// (HARD E = 7e10 Pa, SOFT E = 7e7 Pa; nu 0.25, rho 2650, mu 0.35; jkr laws gamma 0.01 J/m^2)
// the value is the minimum over three scenes of the largest fraction that ends bounded:
//  - head-on impact of two 0.3122 mm spheres at 1 m/s (no RunError, separated, KE gain <= 10%);
//  - 400 Table 2 spheres deposited at rest in a 20 mm quasi-2D box, 3000 steps;
//  - the same with random velocity components up to 0.5 m/s;
// packings: no RunError and KE <= 1.02 (KE0 + released potential energy) + JKR well depth.
// In every non-frictionless law the 1 m/s impact sets the limit (t_c / dt_R ~ E^0.1 v^-0.2).
#include <string_view>

namespace granaria::physics {

struct StableFraction {
  const char* normal;
  const char* tangential;
  double hard;  // E ~ 7e10 Pa
  double soft;  // E ~ 7e7 Pa
};

inline constexpr StableFraction kMeasuredStableFractions[] = {
    {"hertz", "mindlin_deresiewicz", 1.89, 0.947},
    {"jkr", "thornton_adhesive", 1.89, 0.947},
    {"hertz", "mindlin_noslip", 1.89, 0.947},
    {"jkr", "mindlin_noslip", 1.89, 0.947},
    {"linear_spring_dashpot", "mindlin_noslip", 1.46, 0.73},
    // SOFT: 0.215 from 2% energy drift of the undamped, frictionless agitated packing (no
    // dissipation); it first ends in RunError between 0.5 and 0.8.
    {"hertz", "none", 1.89, 0.215},
};

// Young's modulus (Pa) below which the SOFT value applies: the geometric mean of 7e7 and 7e10.
inline constexpr double kSoftModulusThreshold = 2.2e9;

// The measured limit of a law for the softest particle modulus of a scene; 0 if not measured.
constexpr double measured_stable_fraction(std::string_view normal, std::string_view tangential,
                                          double min_youngs_modulus) {
  for (const auto& s : kMeasuredStableFractions)
    if (normal == s.normal && tangential == s.tangential)
      return min_youngs_modulus < kSoftModulusThreshold ? s.soft : s.hard;
  return 0.0;
}

}  // namespace granaria::physics
