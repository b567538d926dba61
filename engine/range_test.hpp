#pragma once
// The pair loop's range test (engine/simulation_impl.hpp, range_stage) for eight slots at a
// time in AVX-512 lanes: slot s (particles i = ci[s], j = cj[s]) is in range when i != j and
// d2 < ((r_i + r_j) + range)^2, d2 = dx dx + dy dy (+ dz dz), dx = x_j - x_i. Each lane does
// the scalar test's IEEE operations in its order (no FMA: -ffp-contract=off), so the same
// slots, and the same d2 for each, as the scalar loop.
#include <cstdint>

#include "physics/lanes.hpp"  // GRANARIA_EIGHT_LANES, cpu_has_eight_lanes()

namespace granaria {

#if defined(GRANARIA_EIGHT_LANES)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"  // GCC bug 105593, as in integrate.hpp
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wpsabi"  // __m512d out of an always-inlined helper
// a[k[0]], ..., a[k[7]] by eight loads (vgatherdpd was slower: integrate.hpp).
__attribute__((target("avx512f"), always_inline)) inline __m512d octet_at(const double* a, const uint32_t* k) {
  return _mm512_set_pd(a[k[7]], a[k[6]], a[k[5]], a[k[4]], a[k[3]], a[k[2]], a[k[1]], a[k[0]]);
}

// Slots [s, e) eight at a time: live[s] = in range; the slots in range appended to sel (their
// d2 to d2s) from cnt on, in ascending order; in quasi-2D each slot's fc (3 doubles a slot
// from fc; unused in 3D) set to +0. sel and d2s need room for 8 entries past the last one
// kept. Returns the first slot left for the scalar loop; cnt is advanced.
template <int Dim>
__attribute__((target("avx512f,avx512vl,bmi2"))) long range_octets(
    long s, long e, const uint32_t* __restrict ci, const uint32_t* __restrict cj, const double* __restrict x,
    const double* __restrict y, const double* __restrict z, const double* __restrict rad, double range,
    uint8_t* __restrict live, double* __restrict fc, uint32_t* __restrict sel, double* __restrict d2s,
    int& cnt) {
  const __m512d rng = _mm512_set1_pd(range);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  for (; s + 7 < e; s += 8) {
    const __m256i vi = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(ci + s));
    const __m256i vj = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(cj + s));
    const uint32_t* I = ci + s;
    const uint32_t* J = cj + s;
    const __m512d dx = _mm512_sub_pd(octet_at(x, J), octet_at(x, I));
    const __m512d dy = _mm512_sub_pd(octet_at(y, J), octet_at(y, I));
    __m512d d2 = _mm512_add_pd(_mm512_mul_pd(dx, dx), _mm512_mul_pd(dy, dy));
    if constexpr (Dim == 3) {
      const __m512d dz = _mm512_sub_pd(octet_at(z, J), octet_at(z, I));
      d2 = _mm512_add_pd(d2, _mm512_mul_pd(dz, dz));
    }
    const __m512d rr = _mm512_add_pd(_mm512_add_pd(octet_at(rad, I), octet_at(rad, J)), rng);
    const unsigned in = _mm512_cmp_pd_mask(d2, _mm512_mul_pd(rr, rr), _CMP_LT_OQ) &
                        _mm256_cmpneq_epi32_mask(vi, vj);  // i = j: a removed row's slot
    const uint64_t bytes = _pdep_u64(in, 0x0101010101010101ull);  // lane k's bit -> byte k
    __builtin_memcpy(live + s, &bytes, 8);
    if constexpr (Dim == 2)  // the eight slots' f_x, f_y, c_z: 24 doubles from fc + 3 s
      for (int k = 0; k < 3; ++k) _mm512_storeu_pd(fc + 3 * s + 8 * k, _mm512_setzero_pd());
    // The kept lanes packed to the front (register forms: the memory forms are slow on AMD).
    const __m256i idx = _mm256_add_epi32(_mm256_set1_epi32(int32_t(s)), lane);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(sel + cnt), _mm256_maskz_compress_epi32(__mmask8(in), idx));
    _mm512_storeu_pd(d2s + cnt, _mm512_maskz_compress_pd(__mmask8(in), d2));
    cnt += __builtin_popcount(in);
  }
  return s;
}
#pragma GCC diagnostic pop
#endif

}  // namespace granaria
