#pragma once
// Whether the eight-lane (AVX-512) forms run: integrate_octets (engine/integrate.hpp),
// range_octets (engine/range_test.hpp), JkrNormal::newton_octets and md_planar_octet
// (physics/mindlin_deresiewicz.hpp). They are compiled on
// x86-64 GCC (GRANARIA_EIGHT_LANES) with target attributes, not for the whole binary, and
// chosen at run time. Each gives the bits of the narrower forms (their tests).
#include <cstdlib>
#include <string_view>

#if defined(__x86_64__) && defined(__GNUC__)
#define GRANARIA_EIGHT_LANES 1
#include <immintrin.h>

namespace granaria {

// Whether this CPU can run them: AVX-512F and VL, and BMI2.
inline bool cpu_has_eight_lanes() {
  return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("bmi2");
}

// Whether they run: the CPU can, unless the environment sets GRANARIA_EIGHT_LANES=0 (the
// narrower forms then run; the same bits).
inline bool eight_lanes() {
  static const bool on = [] {
    const char* v = std::getenv("GRANARIA_EIGHT_LANES");
    return cpu_has_eight_lanes() && !(v && std::string_view(v) == "0");
  }();
  return on;
}

}  // namespace granaria
#endif
