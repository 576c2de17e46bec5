// The Verlet loops of every path: verlet_loops.inc compiled for the baseline x86-64
// target, for AVX2 and for AVX-512. The vector copies only let the compiler use wider
// registers (GCC left the closing kick's max-reduction scalar in the baseline build: a
// quarter of the dilute cloud's time); no contraction, so the same bits.
#include "integration.hpp"

namespace frazil::verlet {

namespace scalar {
#include "verlet_loops.inc"
}  // namespace scalar

#if defined(__x86_64__) && defined(__GNUC__)
#define FRAZIL_VERLET_X86 1
#pragma GCC push_options
#pragma GCC target("avx2")
#pragma GCC optimize("fp-contract=off")
namespace avx2 {
#include "verlet_loops.inc"
double kick_range(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double h, double& a2) {
  return kick(p, a, b, h, a2);
}
double next_moves_range(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt, double h) {
  return next_moves(p, a, b, dt, h);
}
template <bool kClear>
void open_range(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt, double h, double g) {
  open<kClear>(p, a, b, dt, h, g);
}
}  // namespace avx2
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl")
#pragma GCC optimize("fp-contract=off")
namespace avx512 {
#include "verlet_loops.inc"
double kick_range(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double h, double& a2) {
  return kick(p, a, b, h, a2);
}
double next_moves_range(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt, double h) {
  return next_moves(p, a, b, dt, h);
}
template <bool kClear>
void open_range(const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt, double h, double g) {
  open<kClear>(p, a, b, dt, h, g);
}
}  // namespace avx512
#pragma GCC pop_options
#endif

double kick_range(SimdPath path, const VerletArrays& p, std::uint32_t a, std::uint32_t b, double h, double& a2) {
#ifdef FRAZIL_VERLET_X86
  if (path == SimdPath::avx512) return avx512::kick_range(p, a, b, h, a2);
  if (path == SimdPath::avx2) return avx2::kick_range(p, a, b, h, a2);
#endif
  return scalar::kick(p, a, b, h, a2);
}

double next_moves_range(SimdPath path, const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt,
                        double h) {
#ifdef FRAZIL_VERLET_X86
  if (path == SimdPath::avx512) return avx512::next_moves_range(p, a, b, dt, h);
  if (path == SimdPath::avx2) return avx2::next_moves_range(p, a, b, dt, h);
#endif
  return scalar::next_moves(p, a, b, dt, h);
}

template <bool kClear>
void open_range(SimdPath path, const VerletArrays& p, std::uint32_t a, std::uint32_t b, double dt, double h,
                double g) {
#ifdef FRAZIL_VERLET_X86
  if (path == SimdPath::avx512) return avx512::open_range<kClear>(p, a, b, dt, h, g);
  if (path == SimdPath::avx2) return avx2::open_range<kClear>(p, a, b, dt, h, g);
#endif
  scalar::open<kClear>(p, a, b, dt, h, g);
}

template void open_range<true>(SimdPath, const VerletArrays&, std::uint32_t, std::uint32_t, double, double, double);
template void open_range<false>(SimdPath, const VerletArrays&, std::uint32_t, std::uint32_t, double, double, double);

}  // namespace frazil::verlet
