#pragma once
// The value types of the instruction-set paths (contact_kernels.hpp's Ops): plain doubles,
// 4 x double in AVX2 registers, 8 x double in AVX-512 registers, each with the loads,
// stores and gathers of the lane pass. The vector ones are compiled for their target
// only (GCC target pragmas); the CPU is asked at run time which may run (simd.hpp).
// No path contracts a multiply and an add into an FMA: every path rounds each operation
// as the scalar path does (docs/engine.md, "Same bits on every path").
//
// Include this file only after every other header: the pragmas below must not reach
// code shared with other translation units.
#include <immintrin.h>

#include <cmath>
#include <cstdint>

#include "frazil/contact/contact_kernels.hpp"

namespace frazil::simd {

struct Scalar : ScalarOps {
  [[gnu::always_inline]] static V load(const double* p) { return *p; }
  [[gnu::always_inline]] static void store(double* p, V v) { *p = v; }
  [[gnu::always_inline]] static V gather(const double* base, const std::uint32_t* idx) { return base[*idx]; }
  using Owners = std::uint32_t;
  [[gnu::always_inline]] static Owners owners(const std::uint32_t* idx) { return *idx; }
  [[gnu::always_inline]] static V gather_owner(const double* base, Owners i) { return base[i]; }
};

#if defined(__x86_64__) && defined(__GNUC__)
#define FRAZIL_SIMD_X86 1

#pragma GCC push_options
#pragma GCC target("avx2")
#pragma GCC optimize("fp-contract=off")
struct Avx2 {
  typedef double V __attribute__((vector_size(32)));
  typedef long long M __attribute__((vector_size(32)));
  static constexpr int width = 4;
  [[gnu::always_inline]] static V splat(double x) { return V{x, x, x, x}; }
  [[gnu::always_inline]] static V sqrt(V x) { return (V)_mm256_sqrt_pd((__m256d)x); }
  [[gnu::always_inline]] static V pow(V x, double b) {
    for (int l = 0; l < width; ++l) x[l] = std::pow(x[l], b);
    return x;
  }
  [[gnu::always_inline]] static V sel(M m, V a, V b) { return m ? a : b; }
  [[gnu::always_inline]] static M mand(M a, M b) { return a & b; }
  [[gnu::always_inline]] static M mnot(M a) { return ~a; }
  [[gnu::always_inline]] static bool any(M a) { return _mm256_movemask_pd((__m256d)a) != 0; }
  [[gnu::always_inline]] static bool lane_on(M a, int l) { return a[l] != 0; }
  [[gnu::always_inline]] static double lane(V v, int l) { return v[l]; }
  [[gnu::always_inline]] static void set_lane(V& v, int l, double x) { v[l] = x; }
  [[gnu::always_inline]] static V load(const double* p) { return (V)_mm256_loadu_pd(p); }
  [[gnu::always_inline]] static void store(double* p, V v) { _mm256_storeu_pd(p, (__m256d)v); }
  // Four scalar loads: on Zen 2 a vgatherdpd is slower than the loads it replaces
  // (docs/performance.md, "Measurements behind the code").
  [[gnu::always_inline]] static V gather(const double* base, const std::uint32_t* idx) {
    return (V)_mm256_set_pd(base[idx[3]], base[idx[2]], base[idx[1]], base[idx[0]]);
  }
  using Owners = const std::uint32_t*;
  [[gnu::always_inline]] static Owners owners(const std::uint32_t* idx) { return idx; }
  [[gnu::always_inline]] static V gather_owner(const double* base, Owners idx) { return gather(base, idx); }
};
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl")
#pragma GCC optimize("fp-contract=off")
struct Avx512 {
  typedef double V __attribute__((vector_size(64)));
  typedef long long M __attribute__((vector_size(64)));
  static constexpr int width = 8;
  [[gnu::always_inline]] static V splat(double x) { return V{x, x, x, x, x, x, x, x}; }
  [[gnu::always_inline]] static V sqrt(V x) { return (V)_mm512_sqrt_pd((__m512d)x); }
  [[gnu::always_inline]] static V pow(V x, double b) {
    for (int l = 0; l < width; ++l) x[l] = std::pow(x[l], b);
    return x;
  }
  [[gnu::always_inline]] static V sel(M m, V a, V b) { return m ? a : b; }
  [[gnu::always_inline]] static M mand(M a, M b) { return a & b; }
  [[gnu::always_inline]] static M mnot(M a) { return ~a; }
  [[gnu::always_inline]] static bool any(M a) { return _mm512_movepi64_mask((__m512i)a) != 0; }
  [[gnu::always_inline]] static bool lane_on(M a, int l) { return a[l] != 0; }
  [[gnu::always_inline]] static double lane(V v, int l) { return v[l]; }
  [[gnu::always_inline]] static void set_lane(V& v, int l, double x) { v[l] = x; }
  [[gnu::always_inline]] static V load(const double* p) { return (V)_mm512_loadu_pd(p); }
  [[gnu::always_inline]] static void store(double* p, V v) { _mm512_storeu_pd(p, (__m512d)v); }
  [[gnu::always_inline]] static V gather(const double* base, const std::uint32_t* idx) {
    return (V)_mm512_i32gather_pd(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(idx)), base, 8);
  }
  // The owners of 8 consecutive contacts are sorted and mostly span fewer than 8
  // particles (a bed lists 3 contacts per owner): their data is then one contiguous
  // load (masked, so nothing past the span is read) and a permute, cheaper than a gather
  // (docs/performance.md); the same values, so the same bits. Otherwise a gather.
  struct Owners {
    const std::uint32_t* idx;
    std::uint32_t first;
    bool span8;
    __mmask8 mask;
    __m512i perm;
  };
  [[gnu::always_inline]] static Owners owners(const std::uint32_t* idx) {
    Owners o;
    o.idx = idx;
    o.first = idx[0];
    const std::uint32_t span = idx[7] - idx[0];
    o.span8 = span < 8;
    o.mask = static_cast<__mmask8>((2u << (span & 7)) - 1);
    const __m256i rel = _mm256_sub_epi32(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(idx)),
                                         _mm256_set1_epi32(static_cast<int>(o.first)));
    o.perm = _mm512_cvtepu32_epi64(rel);
    return o;
  }
  [[gnu::always_inline]] static V gather_owner(const double* base, const Owners& o) {
    if (o.span8) return (V)_mm512_permutexvar_pd(o.perm, _mm512_maskz_loadu_pd(o.mask, base + o.first));
    return gather(base, o.idx);
  }
};
#pragma GCC pop_options
#endif

}  // namespace frazil::simd
