#pragma once
// The contact law: Hertz normal force, generalised (Tsuji by default) damping with e
// chosen at first touch, Mindlin tangential spring with Coulomb cap, and optional rolling
// resistance, composed in that order (the LAMMPS GRANULAR order). Stateless inline
// functions; the parameters are plain values fixed for a pair type at start-up.
#include <cmath>

#include "frazil/contact/cor_table.hpp"
#include "frazil/contact/damping.hpp"
#include "frazil/contact/geometry.hpp"
#include "frazil/contact/material.hpp"
#include "frazil/contact/restitution.hpp"

namespace frazil {

enum class TangentialModel { none, mindlin };
enum class RollingModel { none, constant_torque };

// Everything the law needs for one pair type (particle-particle or particle-wall).
struct ContactParams {
  PairMaterial material;
  DampingLaw damping;
  ForceRule rule = ForceRule::cut;
  const CorTable* cor = nullptr;
  RestitutionModel restitution;
  TangentialModel tangential = TangentialModel::mindlin;
  double tangential_damping_ratio = 0;
  RollingModel rolling = RollingModel::none;
};

// Hertz elastic force K d^{3/2} (seed Eq. 2), written as 4/3 E* sqrt(R* d) d.
inline double hertz_normal(const PairMaterial& m, double sqrt_rd, double d) {
  return 4.0 / 3.0 * m.e_star * sqrt_rd * d;
}

// Damping coefficient fixed at first touch: e from the restitution model at v0, c from
// the e -> c map, times the dimensional prefactor (physics.md section 2).
inline double first_touch_damping(const ContactParams& p, const ContactGeometry& g) {
  const double v0 = std::fmax(-g.v_n, p.restitution.v_min);
  const double e = p.restitution(v0);
  const double k = hertz_stiffness(p.material.e_star, g.r_star);
  return p.cor->c_for(e) * p.damping.prefactor(g.m_star, k, v0);
}

// Mindlin no-slip stiffness k_t = 8 G* sqrt(R* d).
inline double mindlin_stiffness(const PairMaterial& m, double sqrt_rd) { return 8.0 * m.g_star * sqrt_rd; }

// Energy held by a contact: Hertz 2/5 K d^{5/2} and the Mindlin spring |s|^2 / 2 k_t.
inline double normal_elastic_energy(const PairMaterial& m, double r_star, double d) {
  if (d <= 0) return 0.0;
  return 0.4 * hertz_normal(m, std::sqrt(r_star * d), d) * d;
}
inline double tangential_elastic_energy(const PairMaterial& m, double r_star, double d, Vec3 spring) {
  if (d <= 0) return 0.0;
  return dot(spring, spring) / (2 * mindlin_stiffness(m, std::sqrt(r_star * d)));
}

// The energy ledger is exact for velocity Verlet: over a step the kinetic energy changes by
// the trapezoidal work 1/2 (F_prev + F_now) . v_half dt (up to a telescoping dt^2 F^2 / 8m
// term), so each contact books dissipated = -(that work) - (change of its stored energy).
// A right-endpoint estimate such as F_damp . v dt is off by O(dt / t_c), about 2 % here.
[[gnu::always_inline]] inline void book_work(const ContactGeometry& g, const ContactHistory& h, Vec3 force_now,
                      double f_n_now, double stored_n_change, double stored_t_change, double dt,
                      bool tangential, ContactResult& r) {
  const Vec3 f_mean = 0.5 * (h.force_prev + force_now);
  const double work = dot(f_mean, g.v_rel) * dt;
  if (!tangential) {  // normal force only: all of the work is normal
    r.dissipated_normal = -work - stored_n_change;
    return;
  }
  const double work_n = 0.5 * (dot(h.force_prev, g.n) + f_n_now) * g.v_n * dt;
  r.dissipated_normal = -work_n - stored_n_change;
  // Tangential: the spring rescaling is booked where it happens, damping from its power,
  // slip takes the rest, which makes the tangential books close exactly.
  const double dissipated_t = -(work - work_n) - stored_t_change;
  r.dissipated_slip = dissipated_t - r.dissipated_stiffness - r.dissipated_tangential;
}

// A listed contact whose overlap has just ended: the force of the last step did its last
// half-step of work, and whatever energy was stored is released (the spring's is lost).
template <bool kTangential>
[[gnu::always_inline]] inline ContactResult contact_release(const ContactParams& p, const ContactGeometry& g,
                                                            ContactHistory& h, double dt) {
  ContactResult r;
  const double e_n = normal_elastic_energy(p.material, g.r_star, h.overlap_prev);
  const double e_t = kTangential ? tangential_elastic_energy(p.material, g.r_star, h.overlap_prev, h.spring) : 0.0;
  r.dissipated_stiffness = e_t;
  book_work(g, h, Vec3{}, 0.0, -e_n, -e_t, dt, kTangential, r);
  h = ContactHistory{};
  return r;
}

// Whether contacts of this type carry a tangential force (the caller picks the
// instantiation of contact_force below from it).
inline bool has_tangential(const ContactParams& p) {
  return p.tangential == TangentialModel::mindlin && p.material.friction > 0;
}

// One contact for one step. kTangential must equal has_tangential(p). The square roots
// of the overlap are taken once each (sqrt(R* d), sqrt(R* d_prev)) and shared by the
// Hertz force, the Mindlin stiffness and the stored energies.
template <bool kTangential>
[[gnu::always_inline]] inline ContactResult contact_force(const ContactParams& p, const ContactGeometry& g,
                                                          ContactHistory& h, double dt) {
  if (g.overlap <= 0) return contact_release<kTangential>(p, g, h, dt);
  ContactResult r;
  const PairMaterial& m = p.material;
  const double d = g.overlap;
  const double sqrt_rd = fsqrt(g.r_star * d);
  const double d_prev = h.overlap_prev;
  const bool first_touch = d_prev <= 0;
  const bool tsuji = p.damping.is_tsuji();
  // sqrt(R* d_prev): the Hertz energy and the Mindlin stiffness of the previous step.
  const double sqrt_rd_prev = first_touch ? 0.0 : fsqrt(g.r_star * d_prev);
  if (first_touch) {
    // Stored for Tsuji as C(d) / (R* d)^{1/4}, so that the step needs sqrt(sqrt(R* d))
    // of the root it has anyway instead of two more roots of d.
    h.damping_coeff = first_touch_damping(p, g);
    if (tsuji) h.damping_coeff /= fsqrt(fsqrt(g.r_star));
    h.spring = {};
    h.force_prev = {};
  }
  const double e_n_before = first_touch ? 0.0 : 0.4 * hertz_normal(m, sqrt_rd_prev, d_prev) * d_prev;
  const double approach = -g.v_n;  // d'
  const double f_el = hertz_normal(m, sqrt_rd, d);
  const double damping = h.damping_coeff * (tsuji ? fsqrt(sqrt_rd) : p.damping.overlap_power(d));  // C(d)
  double f_n = f_el + damping * approach;
  if (p.rule == ForceRule::cut && f_n < 0) f_n = 0;
  r.force_on_j = f_n * g.n;

  double e_t_before = 0, e_t_after = 0;
  if constexpr (kTangential) {
    const Vec3 v_t = g.v_rel - g.v_n * g.n;
    const double k_t = mindlin_stiffness(m, sqrt_rd);
    const double half_over_k_t = 0.5 / k_t;
    // Rotate the stored spring into the current tangent plane, keeping its magnitude.
    Vec3 s = h.spring;
    const double s2_old = dot(s, s);
    s = s - dot(s, g.n) * g.n;
    const double s2_proj = dot(s, s);
    if (s2_proj > 0) s = fsqrt(s2_old / s2_proj) * s;
    if (!first_touch) {
      const double inv_k_t_prev = 1.0 / mindlin_stiffness(m, sqrt_rd_prev);
      e_t_before = 0.5 * s2_old * inv_k_t_prev;
      // Unloading: scale the spring force with the stiffness so that no energy is created
      // (the "mindlin_rescale" idea; stored energy |s|^2 / 2 k_t then only decreases).
      if (d < d_prev) {
        s = (k_t * inv_k_t_prev) * s;
        r.dissipated_stiffness = e_t_before - dot(s, s) * half_over_k_t;
      }
    }
    // Incremental spring, then damping, then the Coulomb cap on the total.
    s = s - (k_t * dt) * v_t;
    const double gamma_t = p.tangential_damping_ratio * damping;
    Vec3 f_t = s - gamma_t * v_t;
    const double cap = m.friction * f_n;
    const double f_t2 = dot(f_t, f_t);
    if (f_t2 > cap * cap) {
      f_t = (cap / fsqrt(f_t2)) * f_t;
      s = f_t + gamma_t * v_t;  // the spring that gives the capped force
    }
    r.dissipated_tangential = gamma_t * dot(v_t, v_t) * dt;
    h.spring = s;
    r.tangential = f_t;
    r.force_on_j = r.force_on_j + f_t;
    e_t_after = dot(s, s) * half_over_k_t;
  } else {
    h.spring = {};
  }
  if (p.rolling == RollingModel::constant_torque && m.rolling_friction > 0) {
    // Constant-torque rolling resistance (Ai et al. 2011, Powder Technol. 206, model A):
    // |M_r| = mu_r R* F_n against the relative rolling angular velocity. Its work is
    // booked from its power (right endpoint), not exactly; it is off by default.
    const Vec3 w_roll = g.w_rel - dot(g.w_rel, g.n) * g.n;
    const double w2 = dot(w_roll, w_roll);
    if (w2 > 0) {
      const double m_r = m.rolling_friction * g.r_star * f_n;
      r.rolling_on_i = (-m_r / fsqrt(w2)) * w_roll;
      r.dissipated_rolling = m_r * fsqrt(w2) * dt;
    }
  }
  const double e_n_after = 0.4 * f_el * d;
  book_work(g, h, r.force_on_j, f_n, e_n_after - e_n_before, e_t_after - e_t_before, dt, kTangential, r);
  h.overlap_prev = d;
  h.force_prev = r.force_on_j;
  return r;
}

}  // namespace frazil
