// The Verlet loops of every path: verlet_loops.inc compiled for the baseline x86-64
// target, for AVX2 and for AVX-512. The vector copies only let the compiler use wider
// registers (GCC left the closing kick's max-reduction scalar in the baseline build: a
// quarter of the dilute cloud's time); no contraction, so the same bits.
#include "integration.hpp"

#include <cmath>

#include "frazil/simulation.hpp"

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

namespace frazil {

// Simulation's side: the arrays the loops run on, the per-slab opening kick and drift and
// closing kick the force sweep calls, and the moves the skin monitor is given.

void Simulation::init_forces(int slab) {
  ParticleState& s = state_;
  const double g = config_.gravity;
  const std::uint32_t a = list_.slabs.start[slab], b = list_.slabs.start[slab + 1];
  double* fx = s.fx.data();
  double* fy = s.fy.data();
  double* fz = s.fz.data();
  const double* im = s.inv_mass.data();
  for (std::uint32_t i = a; i < b; ++i) {
    fx[i] = 0;
    fy[i] = 0;
    fz[i] = -g / im[i];
  }
  if (torques_)
    for (std::uint32_t i = a; i < b; ++i) {
      s.tx[i] = 0;
      s.ty[i] = 0;
      s.tz[i] = 0;
    }
}

// Opening half kick and drift of one slab (the first half of velocity Verlet), run by
// the force pass just before the slab's forces are computed; the forces are cleared to
// the weight in the same loop, once they have been used.
void Simulation::open_slab(int slab) {
  const double dt = config_.dt, h = 0.5 * dt;
  open_range<true>(list_.slabs.start[slab], list_.slabs.start[slab + 1], dt, h);
}

// Closing half kick of one slab, once its forces are complete. The kick also gives the
// largest speed of the slab's next drift and its largest acceleration, from which the
// skin monitor knows before the next step starts whether the lists still hold (so that
// the drift can run inside the force pass), and, near half the skin, the exact moves.
void Simulation::kick_slab(int slab, bool steps_behind) {
  const double dt = config_.dt, h = 0.5 * dt;
  const std::uint32_t a = list_.slabs.start[slab], b = list_.slabs.start[slab + 1];
  const verlet::VerletArrays p = verlet_arrays();
  double a2 = 0;
  const double speed = std::sqrt(verlet::kick_range(simd_, p, a, b, h, a2));
  skin_.kicked(slab, speed, std::sqrt(a2), steps_behind,
               [&] { return verlet::next_moves_range(simd_, p, a, b, dt, h); });
}

void Simulation::predict_rebuild() {
  const double dt = config_.dt, h = 0.5 * dt;
  const verlet::VerletArrays p = verlet_arrays();
  skin_.predict([&](int k) {
    return verlet::next_moves_range(simd_, p, list_.slabs.start[k], list_.slabs.start[k + 1], dt, h);
  });
}

template <bool kClear>
void Simulation::open_range(std::uint32_t a, std::uint32_t b, double dt, double h) {
  verlet::open_range<kClear>(simd_, verlet_arrays(), a, b, dt, h, config_.gravity);
}

verlet::VerletArrays Simulation::verlet_arrays() {
  ParticleState& s = state_;
  verlet::VerletArrays p{s.x.data(), s.y.data(), s.z.data(), s.vx.data(), s.vy.data(), s.vz.data(),
                         s.fx.data(), s.fy.data(), s.fz.data(), s.inv_mass.data(), s.x_ref.data(),
                         s.y_ref.data(), s.z_ref.data()};
  if (torques_) {
    p.wx = s.wx.data();
    p.wy = s.wy.data();
    p.wz = s.wz.data();
    p.tx = s.tx.data();
    p.ty = s.ty.data();
    p.tz = s.tz.data();
    p.ii = s.inv_inertia.data();
  }
  return p;
}

template void Simulation::open_range<true>(std::uint32_t, std::uint32_t, double, double);
template void Simulation::open_range<false>(std::uint32_t, std::uint32_t, double, double);

}  // namespace frazil
