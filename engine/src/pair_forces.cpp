// The contacts of one slab: particle-particle contacts in lanes (pair_lanes.hpp, the
// contact law on the chosen path), their forces scattered in list order; wall contacts
// and over-long rows through contact_force (the same law on plain doubles).
#include <omp.h>

#include "frazil/simulation.hpp"
#include "pair_lanes.hpp"

namespace frazil {

namespace {

// Unit normal of wall k, pointing from the particle into the wall, and the overlap.
inline void wall_normal(Wall k, double x, double y, double z, double r, const Domain& d, Vec3& n,
                        double& overlap) {
  switch (k) {
    case Wall::ground: n = {0, 0, -1}; overlap = r - z; break;
    case Wall::x_low: n = {-1, 0, 0}; overlap = r - x; break;
    case Wall::x_high: n = {1, 0, 0}; overlap = r - (d.size_x - x); break;
    case Wall::y_low: n = {0, -1, 0}; overlap = r - y; break;
    default: n = {0, 1, 0}; overlap = r - (d.size_y - y); break;  // Wall::y_high
  }
}

}  // namespace

// Particle i's wall contacts (the wall is body j: R -> inf, m -> inf), added to its sums
// after its particle contacts; shared by the scalar and the lane pass. First touches are
// counted into `impacts` (the thread's tally) as wall impacts.
inline void Simulation::wall_contacts(std::uint32_t i, OwnerSums& acc, ImpactCounts* impacts) {
  const std::uint32_t c0 = list_.wall_row[i], c1 = list_.wall_row[i + 1];
  if (c0 == c1) return;
  const ParticleState& s = state_;
  const double xi = s.x[i], yi = s.y[i], zi = s.z[i], ri = s.radius[i], imi = s.inv_mass[i];
  const Vec3 vi{s.vx[i], s.vy[i], s.vz[i]}, wi{s.wx[i], s.wy[i], s.wz[i]};
  HistoryArrays& W = list_.wall_history;
  const bool tw = tangential_walls_;
  const double dt = config_.dt;
  for (std::uint32_t c = c0; c < c1; ++c) {
    ContactGeometry g;
    wall_normal(list_.wall[c], xi, yi, zi, ri, config_.domain, g.n, g.overlap);
    if (g.overlap <= 0 && W.overlap[c] <= 0) continue;  // apart, and was apart
    g.v_rel = Vec3{-vi.x, -vi.y, -vi.z} - cross(ri * wi, g.n);
    g.v_n = dot(g.v_rel, g.n);
    g.w_rel = wi;
    g.r_star = ri;
    g.m_star = 1.0 / imi;
    ContactHistory h = W.get(c);
    const ContactResult res =
        tw ? contact_force<true>(wall_params_, g, h, dt, impacts, ImpactKind::wall)
           : contact_force<false>(wall_params_, g, h, dt, impacts, ImpactKind::wall);
    W.set(c, h);
    acc.f = acc.f - res.force_on_j;
    acc.t = acc.t + (-ri * cross(g.n, res.tangential) + res.rolling_on_i);
    acc.dn += res.dissipated_normal;
    acc.dtg += res.dissipated_tangential;
    acc.dsl += res.dissipated_slip;
    acc.dst += res.dissipated_stiffness;
    acc.drl += res.dissipated_rolling;
  }
}

// Particle i's summed force, torque and dissipation into the particle arrays.
inline void Simulation::store_owner_sums(std::uint32_t i, const OwnerSums& acc) {
  add_force(i, acc);
  add_dissipation(i, acc);
}

inline void Simulation::add_force(std::uint32_t i, const OwnerSums& acc) {
  ParticleState& s = state_;
  s.fx[i] += acc.f.x;
  s.fy[i] += acc.f.y;
  s.fz[i] += acc.f.z;
  if (torques_) {
    s.tx[i] += acc.t.x;
    s.ty[i] += acc.t.y;
    s.tz[i] += acc.t.z;
  }
}

inline void Simulation::add_dissipation(std::uint32_t i, const OwnerSums& acc) {
  ParticleState& s = state_;
  s.diss_normal[i] += acc.dn;
  if (tangential_pairs_ || tangential_walls_) {
    s.diss_tangential[i] += acc.dtg;
    s.diss_slip[i] += acc.dsl;
    s.diss_stiffness[i] += acc.dst;
  }
  if (config_.rolling == RollingModel::constant_torque) s.diss_rolling[i] += acc.drl;
}

template <bool kT>
void Simulation::owner_forces(std::uint32_t a, std::uint32_t b, ImpactCounts* impacts) {
  ParticleState& s = state_;
  const Domain& dom = config_.domain;
  const bool periodic = dom.sides == Sides::periodic;
  const double lx = dom.size_x, ly = dom.size_y, hx = 0.5 * lx, hy = 0.5 * ly;
  const double dt = config_.dt;
  const ContactParams& pp = pair_params_;
  const bool rolling = config_.rolling == RollingModel::constant_torque;
  const double* __restrict x = s.x.data();
  const double* __restrict y = s.y.data();
  const double* __restrict z = s.z.data();
  const double* __restrict vx = s.vx.data();
  const double* __restrict vy = s.vy.data();
  const double* __restrict vz = s.vz.data();
  const double* __restrict wx = s.wx.data();
  const double* __restrict wy = s.wy.data();
  const double* __restrict wz = s.wz.data();
  const double* __restrict rad = s.radius.data();
  const double* __restrict im = s.inv_mass.data();
  double* __restrict fx = s.fx.data();
  double* __restrict fy = s.fy.data();
  double* __restrict fz = s.fz.data();
  double* __restrict tx = s.tx.data();
  double* __restrict ty = s.ty.data();
  double* __restrict tz = s.tz.data();
  const std::uint32_t* __restrict row = list_.row.data();
  const std::uint32_t* __restrict partner = list_.partner.data();
  HistoryArrays& H = list_.history;
  double* __restrict hd = H.damping.data();
  double* __restrict ho = H.overlap.data();
  double* __restrict hfx = H.fx.data();
  double* __restrict hfy = H.fy.data();
  double* __restrict hfz = H.fz.data();
  double* __restrict hsx = H.sx.data();
  double* __restrict hsy = H.sy.data();
  double* __restrict hsz = H.sz.data();
  for (std::uint32_t i = a; i < b; ++i) {
    if (row[i] == row[i + 1] && list_.wall_row[i] == list_.wall_row[i + 1]) continue;  // nothing listed
    const double xi = x[i], yi = y[i], zi = z[i], ri = rad[i], imi = im[i];
    const Vec3 vi{vx[i], vy[i], vz[i]}, wi{wx[i], wy[i], wz[i]};
    Vec3 fi{}, ti{};
    double dn = 0, dtg = 0, dsl = 0, dst = 0, drl = 0;
    for (std::uint32_t c = row[i]; c < row[i + 1]; ++c) {
      const std::uint32_t j = partner[c];
      double dx = x[j] - xi, dy = y[j] - yi;
      const double dz = z[j] - zi;
      if (periodic) {
        dx = dx > hx ? dx - lx : dx;
        dx = dx < -hx ? dx + lx : dx;
        dy = dy > hy ? dy - ly : dy;
        dy = dy < -hy ? dy + ly : dy;
      }
      const double rj = rad[j], reach = ri + rj;
      const double r2 = dx * dx + dy * dy + dz * dz;
      const double ov_prev = ho[c];
      if (r2 >= reach * reach && ov_prev <= 0) continue;  // apart, and was apart
      const double r = fsqrt(r2), inv_r = 1.0 / r;
      ContactGeometry g;
      g.n = {dx * inv_r, dy * inv_r, dz * inv_r};
      g.overlap = reach - r;
      const Vec3 wj{wx[j], wy[j], wz[j]};
      g.v_rel = Vec3{vx[j] - vi.x, vy[j] - vi.y, vz[j] - vi.z} - cross(rj * wj + ri * wi, g.n);
      g.v_n = dot(g.v_rel, g.n);
      if (rolling) g.w_rel = wi - wj;
      g.r_star = ri * rj / reach;
      if (ov_prev <= 0) g.m_star = 1.0 / (imi + im[j]);  // used at first touch only
      ContactHistory h;
      h.damping_coeff = hd[c];
      h.overlap_prev = ov_prev;
      h.force_prev = {hfx[c], hfy[c], hfz[c]};
      if constexpr (kT) h.spring = {hsx[c], hsy[c], hsz[c]};
      const ContactResult res = contact_force<kT>(pp, g, h, dt, impacts, ImpactKind::pair);
      hd[c] = h.damping_coeff;
      ho[c] = h.overlap_prev;
      hfx[c] = h.force_prev.x;
      hfy[c] = h.force_prev.y;
      hfz[c] = h.force_prev.z;
      if constexpr (kT) {
        hsx[c] = h.spring.x;
        hsy[c] = h.spring.y;
        hsz[c] = h.spring.z;
      }
      fi = fi - res.force_on_j;
      fx[j] += res.force_on_j.x;
      fy[j] += res.force_on_j.y;
      fz[j] += res.force_on_j.z;
      if (kT || rolling) {
        const Vec3 arm = cross(g.n, res.tangential);
        ti = ti + (-ri * arm + res.rolling_on_i);
        const Vec3 tj = -rj * arm - res.rolling_on_i;
        tx[j] += tj.x;
        ty[j] += tj.y;
        tz[j] += tj.z;
      }
      dn += res.dissipated_normal;
      dtg += res.dissipated_tangential;
      dsl += res.dissipated_slip;
      dst += res.dissipated_stiffness;
      drl += res.dissipated_rolling;
    }
    OwnerSums acc{fi, ti, dn, dtg, dsl, dst, drl};
    wall_contacts(i, acc, impacts);
    store_owner_sums(i, acc);
  }
}

// slab_forces with the particle-particle contacts computed in lanes. Each contact's force
// and torque go straight into the particle arrays of both bodies, contact by contact in
// list order, its dissipation into the sums of its lane group; then the walls: a fixed
// order (the list's), so the same bits for any thread count, though not the scalar
// pass's bits (it sums per owner first).
template <bool kT>
void Simulation::slab_forces_lanes(int slab) {
  ParticleState& s = state_;
  const Domain& dom = config_.domain;
  const double dt = config_.dt;
  const ContactParams& pp = pair_params_;
  const double* __restrict x = s.x.data();
  const double* __restrict y = s.y.data();
  const double* __restrict z = s.z.data();
  const double* __restrict vx = s.vx.data();
  const double* __restrict vy = s.vy.data();
  const double* __restrict vz = s.vz.data();
  const double* __restrict wx = s.wx.data();
  const double* __restrict wy = s.wy.data();
  const double* __restrict wz = s.wz.data();
  const double* __restrict rad = s.radius.data();
  const double* __restrict im = s.inv_mass.data();
  double* __restrict fx = s.fx.data();
  double* __restrict fy = s.fy.data();
  double* __restrict fz = s.fz.data();
  double* __restrict tx = s.tx.data();
  double* __restrict ty = s.ty.data();
  double* __restrict tz = s.tz.data();
  const std::uint32_t* __restrict row = list_.row.data();
  const std::uint32_t* __restrict partner = list_.partner.data();
  HistoryArrays& H = list_.history;
  lanes::LaneInputs in;
  in.x = x; in.y = y; in.z = z; in.vx = vx; in.vy = vy; in.vz = vz; in.wx = wx; in.wy = wy; in.wz = wz;
  in.rad = rad;
  in.inv_mass = im;
  in.owner = list_.owner.data();
  in.partner = partner;
  in.hd = H.damping.data(); in.ho = H.overlap.data();
  in.hfx = H.fx.data(); in.hfy = H.fy.data(); in.hfz = H.fz.data();
  in.hsx = H.sx.data(); in.hsy = H.sy.data(); in.hsz = H.sz.data();
  in.periodic = dom.sides == Sides::periodic;
  in.lx = dom.size_x; in.ly = dom.size_y; in.hx = 0.5 * dom.size_x; in.hy = 0.5 * dom.size_y;
  in.params = &pp;
  const int thread = omp_get_thread_num();
  lanes::LaneOut& b = *static_cast<lanes::LaneOut*>(lane_scratch_[thread].get());
  ImpactCounts* impacts = &impact_tally_[thread];
  in.impacts = impacts;
  const LawParams P = law_params(pp, dt);
  const bool roll = P.rolling;
  const SimdPath path = simd_;

  // Owners [oa, ob) whose contacts are [row[oa], row[ob]): lanes, then one flat pass over
  // the contacts, then the owners' walls. Summing per owner in registers first (a loop of
  // 0-8 contacts per owner) cost a mispredicted loop exit per owner; the flat pass,
  // with its extra owner stores, is faster (docs/performance.md).
  const std::uint32_t* __restrict owner = list_.owner.data();
  double* __restrict d_n = s.diss_normal.data();
  double* __restrict d_t = s.diss_tangential.data();
  double* __restrict d_s = s.diss_slip.data();
  double* __restrict d_k = s.diss_stiffness.data();
  const std::uint32_t* __restrict wall_row = list_.wall_row.data();
  HistoryArrays& W = list_.wall_history;
  const double* wall_history[] = {W.damping.data(), W.overlap.data(), W.fx.data(), W.fy.data(),
                                  W.fz.data(),      W.sx.data(),      W.sy.data(), W.sz.data()};
  auto group = [&](std::uint32_t oa, std::uint32_t ob) {
    const std::uint32_t c0 = row[oa], c1 = row[ob];
    // What the group touches only here and sparsely, asked for before its lanes run so
    // that their work hides the misses: the history of its few wall contacts (particles
    // of the bottom layer, one or two cache lines per array) and the first owner's
    // dissipation entries. On a bed larger than the L3 these were memory round trips,
    // one after another (docs/performance.md).
    const std::uint32_t w0 = wall_row[oa], w1 = wall_row[ob];
    if (w0 < w1) {
      for (const double* h : wall_history)
        if (h)
          for (std::uint32_t q = w0 & ~7u; q < w1; q += 8) __builtin_prefetch(h + q, 1, 3);
      __builtin_prefetch(list_.wall.data() + w0, 0, 3);
    }
    __builtin_prefetch(d_n + oa, 1, 3);
    if constexpr (kT) {
      __builtin_prefetch(d_t + oa, 1, 3);
      __builtin_prefetch(d_s + oa, 1, 3);
      __builtin_prefetch(d_k + oa, 1, 3);
    }
    if (roll) lanes::run<kT, true>(path, in, c0, static_cast<int>(c1 - c0), b, P);
    else lanes::run<kT, false>(path, in, c0, static_cast<int>(c1 - c0), b, P);
    OwnerSums g{Vec3{}, Vec3{}, 0.0, 0.0, 0.0, 0.0, 0.0};  // the group's dissipation
    for (std::uint32_t c = c0; c < c1; ++c) {
      const std::uint32_t k = c - c0, i = owner[c], j = partner[c];
      const double Fx = b.Fx[k], Fy = b.Fy[k], Fz = b.Fz[k];
      fx[i] -= Fx;
      fy[i] -= Fy;
      fz[i] -= Fz;
      fx[j] += Fx;
      fy[j] += Fy;
      fz[j] += Fz;
      g.dn += b.dn[k];
      if (roll) {  // the scalar pass's order: -R_i n x F_t + M_r on i, -R_j n x F_t - M_r on j
        const double ax = kT ? b.ax[k] : 0.0, ay = kT ? b.ay[k] : 0.0, az = kT ? b.az[k] : 0.0;
        const double rx = b.rx[k], ry = b.ry[k], rz = b.rz[k], ri = rad[i], rj = rad[j];
        tx[i] += -ri * ax + rx;
        ty[i] += -ri * ay + ry;
        tz[i] += -ri * az + rz;
        tx[j] += -rj * ax - rx;
        ty[j] += -rj * ay - ry;
        tz[j] += -rj * az - rz;
        g.drl += b.drl[k];
      } else if constexpr (kT) {
        const double ax = b.ax[k], ay = b.ay[k], az = b.az[k], ri = rad[i], rj = rad[j];
        tx[i] += -ri * ax;
        ty[i] += -ri * ay;
        tz[i] += -ri * az;
        tx[j] += -rj * ax;
        ty[j] += -rj * ay;
        tz[j] += -rj * az;
      }
      if constexpr (kT) {
        g.dtg += b.dtg[k];
        g.dsl += b.dsl[k];
        g.dst += b.dst[k];
      }
    }
    // The walls: force and torque to the particle, dissipation to the group's sums.
    for (std::uint32_t i = oa; i < ob; ++i) {
      if (wall_row[i] == wall_row[i + 1]) continue;
      OwnerSums acc{Vec3{}, Vec3{}, 0.0, 0.0, 0.0, 0.0, 0.0};
      wall_contacts(i, acc, impacts);
      add_force(i, acc);
      g.dn += acc.dn;
      g.dtg += acc.dtg;
      g.dsl += acc.dsl;
      g.dst += acc.dst;
      g.drl += acc.drl;
    }
    // The group's dissipation, summed in list order, is booked to its first owner: the
    // ledger needs the totals only (the per-particle arrays are its partial sums, in a
    // fixed order), and it saves four owner stores per contact (the walls' likewise, each
    // a cache miss on a large bed).
    add_dissipation(oa, g);
  };

  const std::uint32_t a = list_.slabs.start[slab], e = list_.slabs.start[slab + 1];
  std::uint32_t oa = a;
  for (std::uint32_t i = a; i < e; ++i) {
    const std::uint32_t len = row[i + 1] - row[i];
    if (row[i + 1] - row[oa] > static_cast<std::uint32_t>(lanes::kCap)) {  // i does not fit
      if (oa < i) group(oa, i);
      oa = i;
      if (len > static_cast<std::uint32_t>(lanes::kCap)) {  // a row longer than a group: scalar
        owner_forces<kT>(i, i + 1, impacts);
        oa = i + 1;
        continue;
      }
    }
    if (row[i + 1] - row[oa] >= static_cast<std::uint32_t>(lanes::kChunk)) {
      group(oa, i + 1);
      oa = i + 1;
    }
  }
  if (oa < e) group(oa, e);
}

template void Simulation::slab_forces_lanes<true>(int);
template void Simulation::slab_forces_lanes<false>(int);

}  // namespace frazil
