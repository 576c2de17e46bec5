// The contacts of one slab: particle-particle contacts in lanes (pair_lanes.hpp, the
// contact law on the chosen path), their forces scattered in list order; then the wall
// contacts, in lanes too.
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

struct ParticleSinks {
  double *fx, *fy, *fz, *tx, *ty, *tz;
};

// A lane group's contacts [c0, c1) into the particle arrays, contact by contact in list
// order, and their dissipation into the sums. A function of its own, with its arrays as
// restrict locals: inside the group's lambda every captured array pointer was loaded
// again after each store.
template <bool kT, bool kR>
inline void scatter(const lanes::LaneOut& b, std::uint32_t c0, std::uint32_t c1, const std::uint32_t* __restrict owner,
                    const std::uint32_t* __restrict partner, const double* __restrict rad, const ParticleSinks& out,
                    double& dn, double& dtg, double& dsl, double& dst, double& drl) {
  double* __restrict fx = out.fx;
  double* __restrict fy = out.fy;
  double* __restrict fz = out.fz;
  double* __restrict tx = out.tx;
  double* __restrict ty = out.ty;
  double* __restrict tz = out.tz;
  double sn = dn, stg = dtg, ssl = dsl, sst = dst, srl = drl;
  for (std::uint32_t c = c0; c < c1; ++c) {
    const std::uint32_t k = c - c0;
    if (b.idle[k]) continue;  // nothing to add
    const std::uint32_t i = owner[c], j = partner[c];
    const double Fx = b.Fx[k], Fy = b.Fy[k], Fz = b.Fz[k];
    fx[i] -= Fx;
    fy[i] -= Fy;
    fz[i] -= Fz;
    fx[j] += Fx;
    fy[j] += Fy;
    fz[j] += Fz;
    sn += b.dn[k];
    if constexpr (kR) {  // -R_i n x F_t + M_r on i, -R_j n x F_t - M_r on j
      const double ax = kT ? b.ax[k] : 0.0, ay = kT ? b.ay[k] : 0.0, az = kT ? b.az[k] : 0.0;
      const double rx = b.rx[k], ry = b.ry[k], rz = b.rz[k], ri = rad[i], rj = rad[j];
      tx[i] += -ri * ax + rx;
      ty[i] += -ri * ay + ry;
      tz[i] += -ri * az + rz;
      tx[j] += -rj * ax - rx;
      ty[j] += -rj * ay - ry;
      tz[j] += -rj * az - rz;
      srl += b.drl[k];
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
      stg += b.dtg[k];
      ssl += b.dsl[k];
      sst += b.dst[k];
    }
  }
  dn = sn;
  dtg = stg;
  dsl = ssl;
  dst = sst;
  drl = srl;
}

}  // namespace

// The wall contacts of owners [a, e) (the wall is body j: R -> inf, m -> inf): those
// that touch or touched staged owner by owner, through the law in lanes, then each
// owner's summed into its force and torque and their dissipation into g. First touches
// are counted into `impacts` (the thread's tally) as wall impacts.
void Simulation::wall_lanes(std::uint32_t a, std::uint32_t e, OwnerSums& g, ImpactCounts* impacts) {
  const std::uint32_t* __restrict wall_row = list_.wall_row.data();
  if (wall_row[a] == wall_row[e]) return;
  const ParticleState& s = state_;
  HistoryArrays& W = list_.wall_history;
  const bool tw = tangential_walls_;
  const LawParams P = law_params(wall_params_, config_.dt);
  lanes::WallLanes& w = *static_cast<lanes::WallLanes*>(wall_scratch_[omp_get_thread_num()].get());
  // The staged contacts [0, count) through the law, then into their owners, in order.
  auto flush = [&](int count) {
    if (count == 0) return;
    if (tw) lanes::run_walls<true>(simd_, w, count, P, wall_params_, impacts);
    else lanes::run_walls<false>(simd_, w, count, P, wall_params_, impacts);
    OwnerSums acc{Vec3{}, Vec3{}, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int k = 0; k < count; ++k) {
      const std::uint32_t i = w.particle[k], c = w.contact[k];
      W.damping[c] = w.hd[k];
      W.overlap[c] = w.ho[k];
      W.fx[c] = w.hfx[k]; W.fy[c] = w.hfy[k]; W.fz[c] = w.hfz[k];
      if (!W.sx.empty()) { W.sx[c] = w.hsx[k]; W.sy[c] = w.hsy[k]; W.sz[c] = w.hsz[k]; }
      const Vec3 n{w.nx[k], w.ny[k], w.nz[k]}, tang{w.tx[k], w.ty[k], w.tz[k]};
      acc.f = acc.f - Vec3{w.Fx[k], w.Fy[k], w.Fz[k]};
      acc.t = acc.t + (-s.radius[i] * cross(n, tang) + Vec3{w.rx[k], w.ry[k], w.rz[k]});
      acc.dn += w.dn[k];
      acc.dtg += w.dtg[k];
      acc.dsl += w.dsl[k];
      acc.dst += w.dst[k];
      acc.drl += w.drl[k];
      if (k + 1 == count || w.particle[k + 1] != i) {  // the owner's last
        add_force(i, acc);
        g.dn += acc.dn;
        g.dtg += acc.dtg;
        g.dsl += acc.dsl;
        g.dst += acc.dst;
        g.drl += acc.drl;
        acc = OwnerSums{Vec3{}, Vec3{}, 0.0, 0.0, 0.0, 0.0, 0.0};
      }
    }
  };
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
  const double* __restrict h_d = W.damping.data();
  const double* __restrict h_o = W.overlap.data();
  const double* __restrict h_fx = W.fx.data();
  const double* __restrict h_fy = W.fy.data();
  const double* __restrict h_fz = W.fz.data();
  const bool spring = !W.sx.empty();
  const Wall* __restrict wall = list_.wall.data();
  const std::uint32_t* __restrict wall_particle = list_.wall_particle.data();
  const Domain& dom = config_.domain;
  const std::uint32_t c_end = wall_row[e];
  int count = 0;
  for (std::uint32_t c = wall_row[a]; c < c_end; ++c) {
    const std::uint32_t i = wall_particle[c];
    // A particle's walls stay in one batch (up to five), so that its sum is whole.
    if (count + 5 > lanes::kWallChunk && (count == 0 || w.particle[count - 1] != i)) {
      flush(count);
      count = 0;
    }
    const double ri = rad[i];
    Vec3 n;
    double overlap;
    wall_normal(wall[c], x[i], y[i], z[i], ri, dom, n, overlap);
    if (overlap <= 0 && h_o[c] <= 0) continue;  // apart, and was apart
    const Vec3 vi{vx[i], vy[i], vz[i]}, wi{wx[i], wy[i], wz[i]};
    const Vec3 v_rel = Vec3{-vi.x, -vi.y, -vi.z} - cross(ri * wi, n);
    const int k = count++;
    w.particle[k] = i;
    w.contact[k] = c;
    w.nx[k] = n.x; w.ny[k] = n.y; w.nz[k] = n.z;
    w.d[k] = overlap;
    w.vx[k] = v_rel.x; w.vy[k] = v_rel.y; w.vz[k] = v_rel.z;
    w.vn[k] = dot(v_rel, n);
    w.wx[k] = wi.x; w.wy[k] = wi.y; w.wz[k] = wi.z;
    w.rs[k] = ri;
    w.ms[k] = 1.0 / im[i];
    w.hd[k] = h_d[c];
    w.ho[k] = h_o[c];
    w.hfx[k] = h_fx[c]; w.hfy[k] = h_fy[c]; w.hfz[k] = h_fz[c];
    if (spring) { w.hsx[k] = W.sx[c]; w.hsy[k] = W.sy[c]; w.hsz[k] = W.sz[c]; }
    else w.hsx[k] = w.hsy[k] = w.hsz[k] = 0.0;
  }
  flush(count);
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

// The contacts of one slab, the particle-particle ones in lanes. Each contact's force
// and torque go straight into the particle arrays of both bodies, contact by contact in
// list order, its dissipation into the sums of its lane group, and the walls' likewise:
// a fixed order (the list's), so the same bits for any thread count and on every path.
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
  ImpactCounts* impacts = impact_tally_.of_thread(thread);
  in.impacts = impacts;
  const LawParams P = law_params(pp, dt);
  const bool roll = P.rolling;
  const SimdPath path = simd_;

  // The slab's touching pairs, then its near ones (contact_list.hpp), in groups of
  // kChunk consecutive contacts: lanes, then one flat pass over the group's contacts.
  // Summing per owner in registers first (a loop of 0-8 contacts per owner) cost a
  // mispredicted loop exit per owner; the flat pass, with its extra owner stores, is
  // faster (docs/performance.md). The walls of the owners a touching group reaches come
  // after it (those of owners with no touching pair after the last), while the group's
  // particles are in cache: all of a slab's walls after its pairs cost 10 % more
  // (docs/performance.md).
  const std::uint32_t* __restrict owner = list_.owner.data();
  double* __restrict d_n = s.diss_normal.data();
  double* __restrict d_t = s.diss_tangential.data();
  double* __restrict d_s = s.diss_slip.data();
  double* __restrict d_k = s.diss_stiffness.data();
  const std::uint32_t* __restrict wall_row = list_.wall_row.data();
  HistoryArrays& W = list_.wall_history;
  const double* wall_history[] = {W.damping.data(), W.overlap.data(), W.fx.data(), W.fy.data(),
                                  W.fz.data(),      W.sx.data(),      W.sy.data(), W.sz.data()};
  const std::uint32_t a = list_.slabs.start[slab], e = list_.slabs.start[slab + 1];
  std::uint32_t walls_from = a;  // the first owner whose walls are still to do
  // Contacts [c0, c1), then (a touching group) the walls of the owners up to its last.
  auto group = [&](std::uint32_t c0, std::uint32_t c1, bool touching) {
    const std::uint32_t oa = owner[c0], ob = touching ? owner[c1 - 1] + 1 : walls_from;
    // What the group touches only here and sparsely, asked for before its lanes run so
    // that their work hides the misses: the history of its few wall contacts (particles
    // of the bottom layer, one or two cache lines per array) and the first owner's
    // dissipation entries. On a bed larger than the L3 these were memory round trips,
    // one after another (docs/performance.md).
    const std::uint32_t w0 = wall_row[walls_from], w1 = wall_row[ob];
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
    const ParticleSinks sinks{fx, fy, fz, tx, ty, tz};
    if (roll) scatter<kT, true>(b, c0, c1, owner, partner, rad, sinks, g.dn, g.dtg, g.dsl, g.dst, g.drl);
    else scatter<kT, false>(b, c0, c1, owner, partner, rad, sinks, g.dn, g.dtg, g.dsl, g.dst, g.drl);
    if (touching) {
      wall_lanes(walls_from, ob, g, impacts);
      walls_from = ob;
    }
    // The group's dissipation, summed in list order, is booked to its first owner: the
    // ledger needs the totals only (the per-particle arrays are its partial sums, in a
    // fixed order), and it saves four owner stores per contact (the walls' likewise, each
    // a cache miss on a large bed).
    add_dissipation(oa, g);
  };

  const std::size_t n = list_.particles();
  const std::uint32_t t0 = row[a], t1 = row[e], n0 = row[n + a], n1 = row[n + e];
  const auto chunk = static_cast<std::uint32_t>(lanes::kChunk);
  for (std::uint32_t c = t0; c < t1; c += chunk) group(c, std::min(c + chunk, t1), true);
  if (walls_from < e) {  // the owners after the last touching pair's: their walls alone
    OwnerSums g{Vec3{}, Vec3{}, 0.0, 0.0, 0.0, 0.0, 0.0};
    const std::uint32_t first = walls_from;
    wall_lanes(walls_from, e, g, impacts);
    walls_from = e;
    add_dissipation(first, g);
  }
  for (std::uint32_t c = n0; c < n1; c += chunk) group(c, std::min(c + chunk, n1), false);
}

template void Simulation::slab_forces_lanes<true>(int);
template void Simulation::slab_forces_lanes<false>(int);

}  // namespace frazil
