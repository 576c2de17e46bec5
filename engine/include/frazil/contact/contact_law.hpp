#pragma once
// The contact law: Hertz normal force, generalised (Tsuji by default) damping with e
// chosen at first touch, Mindlin tangential spring with Coulomb cap, and optional rolling
// resistance, composed in that order (the LAMMPS GRANULAR order). Stateless inline
// functions; the parameters are plain values fixed for a pair type at start-up.
#include <cmath>

#include "frazil/contact/contact_kernels.hpp"
#include "frazil/contact/cor_table.hpp"
#include "frazil/contact/damping.hpp"
#include "frazil/contact/geometry.hpp"
#include "frazil/contact/impact_histogram.hpp"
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
// the e -> c map, times the dimensional prefactor (physics.md section 2). The e chosen
// goes to *e_chosen where given (the impact statistics, impact_histogram.hpp).
inline double first_touch_damping(const ContactParams& p, const ContactGeometry& g, double* e_chosen = nullptr) {
  const double v0 = std::fmax(-g.v_n, p.restitution.v_min);
  const double e = p.restitution(v0);
  if (e_chosen) *e_chosen = e;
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

// Whether contacts of this type carry a tangential force (the caller picks the
// instantiation of contact_force below from it).
inline bool has_tangential(const ContactParams& p) {
  return p.tangential == TangentialModel::mindlin && p.material.friction > 0;
}

// The kernels' parameters for a pair type (contact_kernels.hpp).
inline LawParams law_params(const ContactParams& p, double dt) {
  LawParams P;
  P.k43 = 4.0 / 3.0 * p.material.e_star;
  P.k8g = 8.0 * p.material.g_star;
  P.mu = p.material.friction;
  P.mu_r = p.material.rolling_friction;
  P.ratio_t = p.tangential_damping_ratio;
  P.b = p.damping.b;
  P.dt = dt;
  P.cut = p.rule == ForceRule::cut;
  P.tsuji = p.damping.is_tsuji();
  P.rolling = p.rolling == RollingModel::constant_torque && p.material.rolling_friction > 0;
  return P;
}

// The damping coefficient a contact stores at its first touch (for Tsuji divided by
// (R*)^{1/4}, so that the step needs only the root of sqrt(R* d) it has anyway).
inline double stored_damping(const ContactParams& p, double v_n, double r_star, double m_star,
                             double* e_chosen = nullptr) {
  ContactGeometry g{};
  g.v_n = v_n;
  g.r_star = r_star;
  g.m_star = m_star;
  const double c = first_touch_damping(p, g, e_chosen);
  return p.damping.is_tsuji() ? c / fsqrt(fsqrt(r_star)) : c;
}

// A stored damping coefficient at a first touch, the contact counted into `impacts`
// (|v_n| and the e chosen) when given.
inline double counted_first_touch(const ContactParams& p, double v_n, double r_star, double m_star,
                                  ImpactCounts* impacts, ImpactKind kind) {
  double e = 0;
  const double c = stored_damping(p, v_n, r_star, m_star, &e);
  if (impacts) impacts->add(kind, std::fabs(v_n), e);
  return c;
}

// One contact for one step: the scalar instantiation of contact_law (contact_kernels.hpp),
// the law every instruction-set path runs. kTangential must equal has_tangential(p). A
// first touch is counted into `impacts` (as `kind`) when given.
template <bool kTangential>
[[gnu::always_inline]] inline ContactResult contact_force(const ContactParams& p, const ContactGeometry& g,
                                                          ContactHistory& h, double dt,
                                                          ImpactCounts* impacts = nullptr,
                                                          ImpactKind kind = ImpactKind::pair) {
  const LawParams P = law_params(p, dt);
  LawGeometry<double> lg;
  lg.nx = g.n.x;
  lg.ny = g.n.y;
  lg.nz = g.n.z;
  lg.d = g.overlap;
  lg.vx = g.v_rel.x;
  lg.vy = g.v_rel.y;
  lg.vz = g.v_rel.z;
  lg.vn = g.v_n;
  lg.wx = g.w_rel.x;
  lg.wy = g.w_rel.y;
  lg.wz = g.w_rel.z;
  lg.rs = g.r_star;
  LawHistory<double> lh{h.damping_coeff, h.overlap_prev, h.force_prev.x, h.force_prev.y, h.force_prev.z,
                        h.spring.x,      h.spring.y,     h.spring.z};
  LawResult<double> lr;
  contact_law<kTangential, ScalarOps>(P, lg, lh, lr, [&](int) {
    return counted_first_touch(p, g.v_n, g.r_star, g.m_star, impacts, kind);
  });
  h.damping_coeff = lh.damp;
  h.overlap_prev = lh.ovp;
  h.force_prev = {lh.fx, lh.fy, lh.fz};
  h.spring = {lh.sx, lh.sy, lh.sz};
  ContactResult r;
  r.force_on_j = {lr.Fx, lr.Fy, lr.Fz};
  r.tangential = {lr.tx, lr.ty, lr.tz};
  r.rolling_on_i = {lr.rx, lr.ry, lr.rz};
  r.dissipated_normal = lr.dn;
  r.dissipated_tangential = lr.dtg;
  r.dissipated_slip = lr.dsl;
  r.dissipated_stiffness = lr.dst;
  r.dissipated_rolling = lr.drl;
  return r;
}

}  // namespace frazil
