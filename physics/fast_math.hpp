#pragma once
// Cube root for the contact laws' hot paths (M&D theta, paper's eq. for k_t = 8 G* a theta).
// glibc's cbrt is a library call of ~130 instructions (callgrind, HARD silo); this one is
// inline: an exponent-thirds bit estimate (relative error < 4%) and three Halley steps
// x <- x (x^3 + 2c) / (2 x^3 + c) (cubic convergence: 4e-2 -> 1e-5 -> 1e-15 -> rounding).
// Within 1e-15 relative of std::cbrt (FastMath.CubeRootMatchesLibm); deterministic, no
// fast-math. Inputs outside [1e-200, 1e200] (zero, subnormal, inf, NaN) go to std::cbrt.
#include <cmath>
#include <cstdint>
#include <cstring>

namespace granaria::physics {

inline double cbrt_nonneg(double c) {
  if (!(c >= 1e-200 && c <= 1e200)) return std::cbrt(c);  // keeps x^3 and 2 x^3 + c in range
  uint64_t i;
  std::memcpy(&i, &c, sizeof i);
  i = i / 3 + 0x2A9F7893782DA1CEull;  // (exponent bits)/3 + (2/3) bias, tuned
  double x;
  std::memcpy(&x, &i, sizeof x);
  for (int k = 0; k < 3; ++k) {
    const double x3 = x * x * x;
    x = x * (x3 + 2.0 * c) / (2.0 * x3 + c);
  }
  return x;
}

}  // namespace granaria::physics
