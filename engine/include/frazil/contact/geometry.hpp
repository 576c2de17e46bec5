#pragma once
// Kinematics of one contact, computed once per contact and step and passed by const
// reference to every sub-model (normal, damping, tangential, rolling).
#include <cmath>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace frazil {

// The correctly rounded IEEE square root (the same bits as std::sqrt for x >= 0) without
// the errno bookkeeping std::sqrt needs when -fmath-errno is on (a compare and a branch
// per call in the hot loops).
inline double fsqrt(double x) {
#if defined(__SSE2__)
  return _mm_cvtsd_f64(_mm_sqrt_sd(_mm_setzero_pd(), _mm_set_sd(x)));
#else
  return std::sqrt(x);
#endif
}

struct Vec3 {
  double x = 0, y = 0, z = 0;
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

// Contact of body i with body j (a particle or a wall). n points from i to j.
struct ContactGeometry {
  Vec3 n;              // unit normal, i -> j
  double overlap;      // d = R_i + R_j - |x_j - x_i| > 0
  Vec3 v_rel;          // velocity of j's contact point relative to i's
  double v_n;          // v_rel . n (negative while approaching)
  Vec3 w_rel;          // w_i - w_j, for rolling resistance
  double r_star;       // effective radius
  double m_star;       // effective mass
};

// Per-contact history: everything a contact remembers between steps. A contact is in
// touch iff overlap_prev > 0; the first step with overlap > 0 is the first touch.
struct ContactHistory {
  double damping_coeff = 0;  // c m*^{b_m} K^{b_K} v0^{b_v}, fixed at first touch
  double overlap_prev = 0;   // d of the previous step, m
  Vec3 spring;               // Mindlin spring force acting on j, N
  Vec3 force_prev;           // total contact force on j applied last step, N (energy ledger)
};

// What a contact returns for the force gather and the energy ledger.
struct ContactResult {
  Vec3 force_on_j;     // i receives the opposite
  Vec3 tangential;     // F_t on j; torques are -R_i n x F_t on i and -R_j n x F_t on j
  Vec3 rolling_on_i;   // rolling resistance torque on i; j receives the opposite
  double dissipated_normal = 0, dissipated_tangential = 0, dissipated_slip = 0,
         dissipated_stiffness = 0, dissipated_rolling = 0;  // J in this step
};

}  // namespace frazil
