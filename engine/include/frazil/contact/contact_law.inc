// The contact law's kernels, templated on the Ops of a path (contact_kernels.hpp). No
// include guard: included once per instruction-set target, inside that target's
// namespace and GCC target region (contact_kernels.hpp for plain doubles,
// src/pair_lanes.cpp for AVX2 and AVX-512). GCC does not inline a target's operations
// into a template defined outside that target, so the one source is compiled in each
// target's region instead of being defined once outside them all.

namespace law {

// Kinematics of a particle pair from the separation (dx, dy, dz), its length r, the
// sum of the radii, the relative velocity of the centres dv = v_j - v_i and
// ws = R_j w_j + R_i w_i.
template <class O, class V = typename O::V>
[[gnu::always_inline]] inline void pair_geometry(V dx, V dy, V dz, V r, V ri, V rj, V reach, V dvx, V dvy, V dvz,
                                                 V wsx, V wsy, V wsz, LawGeometry<V>& g) {
  const V inv_r = O::splat(1.0) / r;
  g.nx = dx * inv_r;
  g.ny = dy * inv_r;
  g.nz = dz * inv_r;
  g.d = reach - r;
  g.vx = dvx - (wsy * g.nz - wsz * g.ny);
  g.vy = dvy - (wsz * g.nx - wsx * g.nz);
  g.vz = dvz - (wsx * g.ny - wsy * g.nx);
  g.vn = g.vx * g.nx + g.vy * g.ny + g.vz * g.nz;
  g.rs = ri * rj / reach;
}

// Hertz elastic force k43 sqrt(R* d) d.
template <class O, class V = typename O::V>
[[gnu::always_inline]] inline V hertz(const LawParams& P, V sqrt_rd, V d) {
  return P.k43 * sqrt_rd * d;
}

// C(d): the stored coefficient times d^b (Tsuji: the coefficient holds (R*)^{-1/4}, and
// d^{1/4} (R*)^{1/4} is the root of sqrt(R* d)).
template <class O, class V = typename O::V>
[[gnu::always_inline]] inline V damping_factor(const LawParams& P, V damp, V sqrt_rd, V d) {
  return damp * (P.tsuji ? O::sqrt(sqrt_rd) : O::pow(d, P.b));
}

// Normal force: elastic plus damping times the approach speed, cut at zero if asked.
template <class O, class V = typename O::V>
[[gnu::always_inline]] inline V normal_force(const LawParams& P, V f_el, V damping, V vn) {
  const V zero = O::splat(0.0);
  V fn = f_el + damping * (zero - vn);
  if (P.cut) fn = O::sel(fn < zero, zero, fn);
  return fn;
}

// Mindlin spring with the LAMMPS "mindlin_rescale" unloading, dashpot and Coulomb cap.
// s0: the stored spring (zero at a first touch); returns the new spring in s, the force
// in f, and the energies (before, after) and dissipations (stiffness, dashpot) booked.
template <class O, class V = typename O::V, class M = typename O::M>
[[gnu::always_inline]] inline void tangential_force(const LawParams& P, const LawGeometry<V>& g, M first, V ovp,
                                                    V srd, V srp, V fn, V damping, V s0x, V s0y, V s0z,
                                                    LawHistory<V>& s, LawResult<V>& r, V& et_before,
                                                    V& et_after) {
  const V zero = O::splat(0.0);
  const V vtx = g.vx - g.vn * g.nx, vty = g.vy - g.vn * g.ny, vtz = g.vz - g.vn * g.nz;
  const V kt = P.k8g * srd;
  const V hokt = O::splat(0.5) / kt;
  const V inv_ktp = O::splat(1.0) / (P.k8g * srp);
  const V s2_old = s0x * s0x + s0y * s0y + s0z * s0z;
  et_before = O::sel(first, zero, O::splat(0.5) * s2_old * inv_ktp);
  // Rotate into the tangent plane keeping the magnitude.
  const V sdn = s0x * g.nx + s0y * g.ny + s0z * g.nz;
  V tx = s0x - sdn * g.nx, ty = s0y - sdn * g.ny, tz = s0z - sdn * g.nz;
  const V s2p = tx * tx + ty * ty + tz * tz;
  const M rot = s2p > zero;
  const V f_rot = O::sqrt(s2_old / s2p);
  tx = O::sel(rot, f_rot * tx, tx);
  ty = O::sel(rot, f_rot * ty, ty);
  tz = O::sel(rot, f_rot * tz, tz);
  // Unloading: scale the spring with the stiffness so that no energy is created.
  const M unload = O::mand(O::mnot(first), g.d < ovp);
  const V ratio = kt * inv_ktp;
  tx = O::sel(unload, ratio * tx, tx);
  ty = O::sel(unload, ratio * ty, ty);
  tz = O::sel(unload, ratio * tz, tz);
  r.dst = O::sel(unload, et_before - (tx * tx + ty * ty + tz * tz) * hokt, zero);
  // Incremental spring, dashpot, Coulomb cap on the total.
  const V ktdt = kt * P.dt;
  tx = tx - ktdt * vtx;
  ty = ty - ktdt * vty;
  tz = tz - ktdt * vtz;
  const V gt = P.ratio_t * damping;
  V ftx = tx - gt * vtx, fty = ty - gt * vty, ftz = tz - gt * vtz;
  const V cap = P.mu * fn;
  const V ft2 = ftx * ftx + fty * fty + ftz * ftz;
  const M slide = ft2 > cap * cap;
  const V f_cap = cap / O::sqrt(ft2);
  ftx = O::sel(slide, f_cap * ftx, ftx);
  fty = O::sel(slide, f_cap * fty, fty);
  ftz = O::sel(slide, f_cap * ftz, ftz);
  s.sx = O::sel(slide, ftx + gt * vtx, tx);  // the spring that gives the capped force
  s.sy = O::sel(slide, fty + gt * vty, ty);
  s.sz = O::sel(slide, ftz + gt * vtz, tz);
  r.dtg = gt * (vtx * vtx + vty * vty + vtz * vtz) * P.dt;
  r.tx = ftx;
  r.ty = fty;
  r.tz = ftz;
  et_after = (s.sx * s.sx + s.sy * s.sy + s.sz * s.sz) * hokt;
}

// Constant-torque rolling resistance (Ai et al. 2011, Powder Technol. 206, model A):
// |M_r| = mu_r R* F_n against the relative rolling angular velocity. Its work is booked
// from its power (right endpoint), not exactly.
template <class O, class V = typename O::V>
[[gnu::always_inline]] inline void rolling_torque(const LawParams& P, const LawGeometry<V>& g, V fn,
                                                  LawResult<V>& r) {
  const V zero = O::splat(0.0);
  const V wn = g.wx * g.nx + g.wy * g.ny + g.wz * g.nz;
  const V wrx = g.wx - wn * g.nx, wry = g.wy - wn * g.ny, wrz = g.wz - wn * g.nz;
  const V w2 = wrx * wrx + wry * wry + wrz * wrz;
  const typename O::M rolls = w2 > zero;
  const V m_r = P.mu_r * g.rs * fn;
  const V w = O::sqrt(w2);
  const V k = (zero - m_r) / w;
  r.rx = O::sel(rolls, k * wrx, zero);
  r.ry = O::sel(rolls, k * wry, zero);
  r.rz = O::sel(rolls, k * wrz, zero);
  r.drl = O::sel(rolls, m_r * w * P.dt, zero);
}

}  // namespace law

// One step of a lane of contacts, in touch now or before (a contact apart and apart
// before gives zeros; callers skip those). The history h is read and rewritten (zero
// once apart). first_touch(l) gives the stored damping coefficient of lane l at its
// first touch. With kT the contacts carry the Mindlin tangential force.
//
// The energy ledger is exact for velocity Verlet: over a step the kinetic energy changes
// by the trapezoidal work 1/2 (F_prev + F_now) . v_half dt (up to a telescoping
// dt^2 F^2 / 8m term), so each contact books dissipated = -(that work) - (change of its
// stored energy); the tangential spring rescaling is booked where it happens, damping
// from its power, and slip takes the rest, which makes the tangential books close
// exactly. A released contact books the last half step of work of its previous force
// and frees its stored energy (the spring's is lost).
template <bool kT, class O, class FirstTouch, class V = typename O::V, class M = typename O::M>
[[gnu::always_inline]] inline void contact_law(const LawParams& P, const LawGeometry<V>& g, LawHistory<V>& h,
                                               LawResult<V>& r, FirstTouch&& first_touch) {
  const V zero = O::splat(0.0), half = O::splat(0.5);
  const V ovp = h.ovp;
  const M first = ovp <= zero, touching = g.d > zero;
  V damp = h.damp;
  const M fresh = O::mand(first, touching);
  if (O::any(fresh)) [[unlikely]] {
    for (int l = 0; l < O::width; ++l)
      if (O::lane_on(fresh, l)) O::set_lane(damp, l, first_touch(l));
  }
  // The previous step: sqrt(R* d_prev), the stored Hertz energy, the force (zero at a
  // first touch).
  const V srp = O::sel(first, zero, O::sqrt(g.rs * O::sel(first, zero, ovp)));
  const V en_before = O::sel(first, zero, O::splat(0.4) * law::hertz<O>(P, srp, ovp) * ovp);
  const V fpx = O::sel(first, zero, h.fx), fpy = O::sel(first, zero, h.fy), fpz = O::sel(first, zero, h.fz);
  // In touch (garbage, never selected, on released lanes).
  const V d = g.d;
  const V srd = O::sqrt(g.rs * d);
  const V fel = law::hertz<O>(P, srd, d);
  const V damping = law::damping_factor<O>(P, damp, srd, d);
  V fn = law::normal_force<O>(P, fel, damping, g.vn);
#ifdef FRAZIL_MUTATE_LANES
  // The mutation check of the lane test (engine/CMakeLists.txt, ContactLanes.*): the
  // normal force of the FRAZIL_MUTATE_LANES-wide path one unit in the last place off.
  if constexpr (O::width == FRAZIL_MUTATE_LANES) fn = fn * O::splat(1.0 + 0x1p-52);
#endif
  V Fx = fn * g.nx, Fy = fn * g.ny, Fz = fn * g.nz;
  const V en_after = O::splat(0.4) * fel * d;
  // Released: the last half step of work of the previous force.
  const V work_r = (half * fpx * g.vx + half * fpy * g.vy + half * fpz * g.vz) * P.dt;
  LawHistory<V> s{};
  V dn, dsl, dn_rel, dsl_rel = zero, dst_rel = zero;
  r.dtg = zero;
  r.dst = zero;
  r.tx = r.ty = r.tz = zero;
  if constexpr (kT) {
    const V s0x = O::sel(first, zero, h.sx), s0y = O::sel(first, zero, h.sy), s0z = O::sel(first, zero, h.sz);
    V et_before, et_after;
    law::tangential_force<O>(P, g, first, ovp, srd, srp, fn, damping, s0x, s0y, s0z, s, r, et_before, et_after);
    Fx = Fx + r.tx;
    Fy = Fy + r.ty;
    Fz = Fz + r.tz;
    const V fmx = half * (fpx + Fx), fmy = half * (fpy + Fy), fmz = half * (fpz + Fz);
    const V work = (fmx * g.vx + fmy * g.vy + fmz * g.vz) * P.dt;
    const V fpn = fpx * g.nx + fpy * g.ny + fpz * g.nz;
    const V work_n = half * (fpn + fn) * g.vn * P.dt;
    dn = (zero - work_n) - (en_after - en_before);
    const V diss_t = (zero - (work - work_n)) - (et_after - et_before);
    dsl = diss_t - r.dst - r.dtg;
    const V work_n_r = half * (fpn + zero) * g.vn * P.dt;
    dn_rel = (zero - work_n_r) - (zero - en_before);
    const V diss_t_r = (zero - (work_r - work_n_r)) - (zero - et_before);
    dst_rel = et_before;
    dsl_rel = diss_t_r - dst_rel;
  } else {
    const V fmx = half * (fpx + Fx), fmy = half * (fpy + Fy), fmz = half * (fpz + Fz);
    const V work = (fmx * g.vx + fmy * g.vy + fmz * g.vz) * P.dt;
    dn = (zero - work) - (en_after - en_before);
    dsl = zero;
    dn_rel = (zero - work_r) - (zero - en_before);
  }
  r.rx = r.ry = r.rz = r.drl = zero;
  if (P.rolling) law::rolling_torque<O>(P, g, fn, r);
  // Select the branch: results and the new history.
  r.Fx = O::sel(touching, Fx, zero);
  r.Fy = O::sel(touching, Fy, zero);
  r.Fz = O::sel(touching, Fz, zero);
  r.dn = O::sel(touching, dn, dn_rel);
  r.dsl = O::sel(touching, dsl, dsl_rel);
  r.dst = O::sel(touching, r.dst, dst_rel);
  r.dtg = O::sel(touching, r.dtg, zero);
  r.tx = O::sel(touching, r.tx, zero);
  r.ty = O::sel(touching, r.ty, zero);
  r.tz = O::sel(touching, r.tz, zero);
  r.rx = O::sel(touching, r.rx, zero);
  r.ry = O::sel(touching, r.ry, zero);
  r.rz = O::sel(touching, r.rz, zero);
  r.drl = O::sel(touching, r.drl, zero);
  h.damp = O::sel(touching, damp, zero);
  h.ovp = O::sel(touching, d, zero);
  h.fx = r.Fx;
  h.fy = r.Fy;
  h.fz = r.Fz;
  if constexpr (kT) {
    h.sx = O::sel(touching, s.sx, zero);
    h.sy = O::sel(touching, s.sy, zero);
    h.sz = O::sel(touching, s.sz, zero);
  } else {
    h.sx = h.sy = h.sz = zero;
  }
}

