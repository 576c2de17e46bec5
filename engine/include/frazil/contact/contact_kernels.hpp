#pragma once
// The contact law, written once over a value type: plain doubles (one contact), or a
// vector of 4 (AVX2) or 8 (AVX-512) contacts, one per lane. `Ops` supplies the value type
// V, its mask type M and the few operations that differ between them (ScalarOps below;
// the vector ones in src/simd/lane_ops.hpp). Every lane evaluates the same expression
// tree as the scalar instantiation, operation for operation: no operation is fused (no
// FMA, -ffp-contract=off everywhere, docs/engine.md) or reordered, and both branches of
// a choice are evaluated and one selected, so every path gives the same bits.
//
// The kernels themselves are in contact_law.inc, one source compiled once per target.
// contact_force (contact_law.hpp) is the ScalarOps instantiation; the engine's lane pass
// (src/pair_lanes.cpp) runs the same kernels over lanes of listed contacts. A new
// normal, damping, tangential or rolling model is one kernel here and runs on every path
// (docs/extending.md).
#include <cmath>

#include "frazil/contact/geometry.hpp"

namespace frazil {

// The scalar "lane": one contact.
struct ScalarOps {
  using V = double;
  using M = bool;
  static constexpr int width = 1;
  [[gnu::always_inline]] static V splat(double x) { return x; }
  [[gnu::always_inline]] static V sqrt(V x) { return fsqrt(x); }
  [[gnu::always_inline]] static V pow(V x, double b) { return std::pow(x, b); }
  [[gnu::always_inline]] static V sel(M m, V a, V b) { return m ? a : b; }
  [[gnu::always_inline]] static M mand(M a, M b) { return a && b; }
  [[gnu::always_inline]] static M mnot(M a) { return !a; }
  [[gnu::always_inline]] static bool any(M a) { return a; }
  [[gnu::always_inline]] static bool lane_on(M a, int) { return a; }
  [[gnu::always_inline]] static double lane(V v, int) { return v; }
  [[gnu::always_inline]] static void set_lane(V& v, int, double x) { v = x; }
};

// The parameters of one pair type, as the kernels use them.
struct LawParams {
  double k43 = 0;        // 4/3 E*: Hertz force K d^{3/2} = k43 sqrt(R* d) d
  double k8g = 0;        // 8 G*: Mindlin stiffness k_t = k8g sqrt(R* d)
  double mu = 0;         // Coulomb friction
  double mu_r = 0;       // rolling friction (with rolling)
  double ratio_t = 0;    // tangential damping ratio
  double b = 0.25;       // damping exponent of d (Tsuji 1/4)
  double dt = 0;
  bool cut = true;       // F_n < 0 set to 0
  bool tsuji = true;     // C(d) from the root of sqrt(R* d) at hand (stored coefficient / (R*)^{1/4})
  bool rolling = false;  // constant-torque rolling resistance
};

// Kinematics of a lane of contacts (ContactGeometry without m*, which only the first
// touch uses, through its callback).
template <class V>
struct LawGeometry {
  V nx, ny, nz;  // unit normal i -> j
  V d;           // overlap
  V vx, vy, vz;  // velocity of j's contact point relative to i's
  V vn;          // v . n
  V wx, wy, wz;  // w_i - w_j (rolling only)
  V rs;          // R*
};

// The history, read before and written after the step.
template <class V>
struct LawHistory {
  V damp, ovp, fx, fy, fz, sx, sy, sz;
};

template <class V>
struct LawResult {
  V Fx, Fy, Fz;    // force on j (i gets the opposite)
  V tx, ty, tz;    // tangential force on j
  V rx, ry, rz;    // rolling torque on i (j gets the opposite)
  V dn, dtg, dsl, dst, drl;
};

#include "frazil/contact/contact_law.inc"

}  // namespace frazil
