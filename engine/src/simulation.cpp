#include "frazil/simulation.hpp"

#include <immintrin.h>
#include <omp.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <thread>

#include "integration.hpp"
#include "pair_lanes.hpp"

namespace frazil {

double Diagnostics::get(const std::string& name) const {
  for (const auto& [k, v] : values)
    if (k == name) return v;
  throw std::out_of_range("no diagnostic named " + name);
}

namespace {

ContactParams make_params(const SimConfig& c, const Material& a, const Material& b,
                          const RestitutionModel& restitution) {
  ContactParams p;
  p.material = mix(a, b);
  p.damping.b = c.damping_b;
  p.rule = c.rule;
  p.cor = &CorTable::get(c.damping_b, c.rule);
  p.restitution = restitution;
  p.restitution.finalize();
  p.tangential = c.tangential;
  p.tangential_damping_ratio = c.tangential_damping_ratio;
  p.rolling = c.rolling;
  return p;
}

// Unit normal of wall k, pointing from the particle into the wall, and the overlap.
inline void wall_normal(int k, double x, double y, double z, double r, const Domain& d, Vec3& n,
                        double& overlap) {
  switch (k) {
    case 0: n = {0, 0, -1}; overlap = r - z; break;
    case 1: n = {-1, 0, 0}; overlap = r - x; break;
    case 2: n = {1, 0, 0}; overlap = r - (d.size_x - x); break;
    case 3: n = {0, -1, 0}; overlap = r - y; break;
    default: n = {0, 1, 0}; overlap = r - (d.size_y - y); break;
  }
}

}  // namespace


Simulation::Simulation(const SimConfig& config) : config_(config) {
  pair_params_ = make_params(config_, config_.particle_material, config_.particle_material,
                             config_.particle_restitution);
  wall_params_ = make_params(config_, config_.particle_material, config_.wall_material,
                             config_.wall_restitution);
  tangential_pairs_ = has_tangential(pair_params_);
  tangential_walls_ = has_tangential(wall_params_);
  torques_ = tangential_pairs_ || tangential_walls_ || config_.rolling == RollingModel::constant_torque;
  rolling_ = config_.rolling == RollingModel::constant_torque;
  simd_ = simd_resolve(config_.simd);
}

Simulation::Simulation(const SimConfig& config, const ParticleInit& init) : Simulation(config) {
  const std::size_t n = init.size();
  state_.resize(n);
  const double rho = config_.particle_material.density;
  for (std::size_t i = 0; i < n; ++i) {
    state_.id[i] = static_cast<std::uint32_t>(i);
    state_.x[i] = init.x[i];
    state_.y[i] = init.y[i];
    state_.z[i] = init.z[i];
    state_.vx[i] = init.vx[i];
    state_.vy[i] = init.vy[i];
    state_.vz[i] = init.vz[i];
    if (!init.wx.empty()) {
      state_.wx[i] = init.wx[i];
      state_.wy[i] = init.wy[i];
      state_.wz[i] = init.wz[i];
    }
    const double r = init.radius[i];
    const double m = rho * 4.0 / 3.0 * M_PI * r * r * r;
    state_.radius[i] = r;
    state_.inv_mass[i] = 1.0 / m;
    state_.inv_inertia[i] = 1.0 / (0.4 * m * r * r);
  }
  build_lists(false);
  compute_forces(false);
  predict_rebuild();
  const Diagnostics d = diagnostics();
  initial_energy_ = d.get("total_energy");
  initial_potential_ = d.get("potential_energy");
}

void Simulation::build_lists(bool from_reference) {
  ParticleState& s = state_;
  r_max_ = s.size() ? *std::max_element(s.radius.begin(), s.radius.end()) : 0.0;
  skin_abs_ = config_.skin * r_max_;
  const double cutoff = 2 * r_max_ + skin_abs_;
  const std::size_t n = s.size();
  const Domain& dom = config_.domain;
  old_to_new_.resize(n);
  if (!from_reference) {
    if (dom.sides == Sides::periodic) {
#pragma omp parallel for schedule(static)
      for (std::size_t i = 0; i < n; ++i) {
        s.x[i] -= dom.size_x * std::floor(s.x[i] / dom.size_x);
        s.y[i] -= dom.size_y * std::floor(s.y[i] / dom.size_y);
        // floor can round a value just below 0 up to size: keep [0, size).
        if (s.x[i] >= dom.size_x) s.x[i] = 0;
        if (s.y[i] >= dom.size_y) s.y[i] = 0;
      }
    }
  }
  // Lists are built from the reference positions, so a restored checkpoint (reference
  // positions already in slab order) rebuilds the very same lists. Sorting them again
  // finds the same grid, order and slab bounds: the positions are the same, only permuted.
  const CellGrid grid = make_slab_grid(dom, cutoff, from_reference ? s.z_ref : s.z);
  SlabLayout layout = make_slabs(grid);
  if (!from_reference) {
    slab_sort_order(grid, layout, s.x, s.y, s.z, order_, keys_);
    s.permute(order_, permute_buffer_);
    for (std::size_t k = 0; k < n; ++k) old_to_new_[order_[k]] = static_cast<std::uint32_t>(k);
    s.x_ref = s.x;
    s.y_ref = s.y;
    s.z_ref = s.z;
  } else {
    slab_sort_order(grid, layout, s.x_ref, s.y_ref, s.z_ref, order_, keys_);  // only the slab bounds are used
    for (std::size_t k = 0; k < n; ++k) old_to_new_[k] = static_cast<std::uint32_t>(k);
  }
  build_contact_list(grid, layout, dom, skin_abs_, s.x_ref, s.y_ref, s.z_ref, s.radius,
                     tangential_pairs_ || tangential_walls_, spare_, &list_scratch_);
  transfer_history(list_, old_to_new_, spare_);
  std::swap(list_, spare_);
#if defined(__GLIBC__)
  // The lists grew (a bed forming): hand the freed blocks' pages back, so the resident
  // set is what is held, not what was held before (large arrays come from the heap).
  const std::size_t held = list_.bytes() + spare_.bytes();
  if (held > list_bytes_seen_) malloc_trim(0);
  list_bytes_seen_ = std::max(list_bytes_seen_, held);
#endif
  slab_disp2_.assign(static_cast<std::size_t>(list_.slabs.count), 0.0);
  slab_reach_.assign(static_cast<std::size_t>(list_.slabs.count), 0.0);  // x = x_ref, or predict_rebuild sets it
  // Unknown until the first closing kicks on these lists: no step pairs before them.
  slab_speed_.assign(static_cast<std::size_t>(list_.slabs.count), std::numeric_limits<double>::infinity());
  slab_accel_.assign(static_cast<std::size_t>(list_.slabs.count), std::numeric_limits<double>::infinity());
  late_list_.assign(static_cast<std::size_t>(list_.slabs.count), 0);
}

void Simulation::rebuild() {
  build_lists(false);
  ++rebuilds_;
  predict_rebuild();
}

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

// Closing half kick of one slab, and whether the next step's drift can take one of its
// particles more than half the skin from where the lists were built, so that the next
// step knows before it starts whether its lists still hold and the drift can run inside
// the force pass. The kick returns the largest speed of that drift; dt times it, summed
// over the steps since the build, bounds how far any particle of the slab can be from
// its list position (slab_reach_). Only when the bound comes near half the skin is the
// exact move computed (with the very operations open_slab will do, so the same bits and
// the same rebuilds as checking every step): the list positions, three arrays otherwise
// read from memory once per step, are left alone (paired runs, 128k bed: -2 %).
void Simulation::kick_slab(int slab, bool steps_behind) {
  const double dt = config_.dt, h = 0.5 * dt;
  const std::uint32_t a = list_.slabs.start[slab], b = list_.slabs.start[slab + 1];
  const verlet::VerletArrays p = verlet_arrays();
  double& reach = slab_reach_[slab];
  double a2 = 0;
  const double speed = std::sqrt(verlet::kick_range(simd_, p, a, b, h, a2));
  reach += dt * speed;
  slab_speed_[slab] = speed;
  slab_accel_[slab] = std::sqrt(a2);
  // 0.999: the bound is exact arithmetic, and a drift rounds by some 1e-15 m; a million
  // drifts stay far inside the margin (0.4 um of a 0.4 mm half skin).
  const double half_skin = 0.5 * skin_abs_;
  slab_disp2_[slab] = reach < 0.999 * half_skin ? 0.0 : verlet::next_moves_range(simd_, p, a, b, dt, h);
  // Later steps of a group have begun behind this one on the lists of this build, which
  // group_fits promised would hold. Record where the promise failed.
  if (steps_behind && slab_disp2_[slab] > half_skin * half_skin) late_list_[slab] = 1;
}

// Opening half kick and drift of one slab (the first half of velocity Verlet), run by
// the force pass just before the slab's forces are computed; the forces are cleared to
// the weight in the same loop, once they have been used.
void Simulation::open_slab(int slab) {
  const double dt = config_.dt, h = 0.5 * dt;
  open_range<true>(list_.slabs.start[slab], list_.slabs.start[slab + 1], dt, h);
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

// Whether the next step's drift takes any particle more than half the skin from where
// the lists were built (after a force pass without kick, a forced rebuild or a restore),
// and how far it takes each slab's particles: the start of the bound kick_slab keeps
// (the next drift happens before the next kick adds to it).
void Simulation::predict_rebuild() {
  const double dt = config_.dt, h = 0.5 * dt;
  const verlet::VerletArrays p = verlet_arrays();
  for (int k = 0; k < list_.slabs.count; ++k) {
    const double r2 = verlet::next_moves_range(simd_, p, list_.slabs.start[k], list_.slabs.start[k + 1], dt, h);
    slab_reach_[static_cast<std::size_t>(k)] = std::sqrt(r2);
    slab_disp2_[static_cast<std::size_t>(k)] = r2;
  }
  decide_rebuild();
}

// From every slab's largest next move (slab_disp2_: the closing kicks', or predict_rebuild's).
void Simulation::decide_rebuild() {
  const double half_skin = 0.5 * skin_abs_;
  double d2max = 0;
  for (const double d2 : slab_disp2_) d2max = d2max > d2 ? d2max : d2;
  rebuild_due_ = d2max > half_skin * half_skin;
}

// Particle i's wall contacts (the wall is body j: R -> inf, m -> inf), added to its sums
// after its particle contacts; shared by the scalar and the lane pass.
inline void Simulation::wall_contacts(std::uint32_t i, OwnerSums& acc) {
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
        tw ? contact_force<true>(wall_params_, g, h, dt) : contact_force<false>(wall_params_, g, h, dt);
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
void Simulation::owner_forces(std::uint32_t a, std::uint32_t b) {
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
      const ContactResult res = contact_force<kT>(pp, g, h, dt);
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
    wall_contacts(i, acc);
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
  lanes::LaneOut& b = *static_cast<lanes::LaneOut*>(lane_scratch_[omp_get_thread_num()].get());
  const LawParams P = law_params(pp, dt);
  const bool roll = P.rolling;
  const SimdPath path = simd_;

  // Owners [oa, ob) whose contacts are [row[oa], row[ob]): lanes, then one flat pass over
  // the contacts, then the owners' walls. Summing per owner in registers first (a loop of
  // 0-8 contacts per owner) cost a mispredicted loop exit per owner; the flat pass,
  // with its extra owner stores, is faster (paired runs: 8k bed -6 %, 128k bed -7 %).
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
    // one after another: the walls took 1.2 of 8.1 G cycles of the 128k bed's contact
    // pass against 0.56 of 6.2 on the 32k bed.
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
      wall_contacts(i, acc);
      add_force(i, acc);
      g.dn += acc.dn;
      g.dtg += acc.dtg;
      g.dsl += acc.dsl;
      g.dst += acc.dst;
      g.drl += acc.drl;
    }
    // The group's dissipation, summed in list order, is booked to its first owner: the
    // ledger needs the totals only (the per-particle arrays are its partial sums, in a
    // fixed order), and four owner stores per contact fewer is 5 % of the 8k bed's step
    // (the walls' likewise, each a cache miss on a large bed).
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
        owner_forces<kT>(i, i + 1);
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

// The force pass as a sweep over the slabs. A slab writes only to itself and the next
// one (every listed pair is owned by its particle in the lower slab), so sweeping slab
// by slab, "open the next slab, compute this slab's contacts, kick this slab" keeps two
// slabs in cache and completes every slab as soon as its contacts are done: a particle
// of slab s receives the contacts of slab s-1, then those of slab s.
//
// For threads the slabs are cut into chunks, fixed by the slab count alone (never by the
// thread count). A chunk's first slab b is where two sweeps meet: the chunk's head
// (opening b and b+1, then the contacts of b) runs before the contacts of b-1 (the
// previous chunk's tail), so a particle of slab b receives the contacts of b, then those
// of b-1, under any schedule. Each thread takes a run of chunks and sweeps it: head,
// body (the plain sweep), the next chunk's head, this chunk's tail (the contacts of its
// last slab, then the closing kicks of that slab and of the next chunk's first). A tail
// whose next chunk belongs to another thread waits for that chunk's head (a flag stamped
// per pass; its thread did it first, so it is almost always long done). No two threads
// ever write the same particle at once, and every particle receives its contributions
// in an order fixed by the grid: the results are bitwise the same for any thread count.
//
// With open, each slab is given its opening half kick and drift right before the first
// contacts that read it (nothing earlier in the step reads it any more); without, its
// forces are only set to the weight. Chunks of 2 slabs are the even/odd scheme this
// replaced (engine 760b448); longer chunks bring a slab back to the cache one slab after
// its drift instead of three (docs/performance.md).
int Simulation::chunk_count(int slabs) {
  // A chunk is 2 slabs or more (its head opens two); up to 16 chunks let 16 threads work.
  return std::max(1, std::min(slabs / 2, kMaxChunks));
}

template <bool kT>
void Simulation::force_sweep(bool kick, bool open) {
  // Called by every thread of a parallel region.
  const SlabLayout& L = list_.slabs;
  const int ns = L.count, nc = chunk_count(ns);
  const int threads = omp_get_num_threads(), me = omp_get_thread_num();
  const int c0 = static_cast<int>(static_cast<std::int64_t>(me) * nc / threads);
  const int c1 = static_cast<int>(static_cast<std::int64_t>(me + 1) * nc / threads);
  const std::int64_t stamp = pass_;
  auto first = [&](int j) { return static_cast<int>(static_cast<std::int64_t>(j) * ns / nc); };
  auto prepare = [&](int s) {
    if (open) open_slab(s);
    else init_forces(s);
  };
  auto contacts = [&](int s) {
    slab_forces_lanes<kT>(s);
  };
  auto head = [&](int j) {
    const int b = first(j);
    prepare(b);
    if (b + 1 < first(j + 1)) prepare(b + 1);
    contacts(b);
    head_done_[j].store(stamp, std::memory_order_release);
  };
  auto body = [&](int j) {
    for (int s = first(j) + 1; s + 1 < first(j + 1); ++s) {
      prepare(s + 1);
      contacts(s);
      if (kick) kick_slab(s, false);
    }
  };
  auto tail = [&](int j) {
    const int s = first(j + 1) - 1;
    if (s == first(j)) return;  // a one-slab chunk (a single slab): its head did it all
    const int next = L.next(s);
    if (next >= 0) {
      const int owner = next == 0 ? 0 : j + 1;  // the chunk whose head opened `next`
      if (owner < c0 || owner >= c1) {
        // Almost always done long ago; with more threads than cores, let it be scheduled.
        for (int spins = 0; head_done_[owner].load(std::memory_order_acquire) != stamp; ++spins) {
          if (spins < 4096) _mm_pause();
          else std::this_thread::yield();
        }
      }
    }
    contacts(s);
    if (kick) {
      kick_slab(s, false);
      if (next >= 0) kick_slab(next, false);
    }
  };
  if (c0 < c1) head(c0);
  for (int j = c0; j < c1; ++j) {
    body(j);
    if (j + 1 < c1) head(j + 1);
    tail(j);
  }
}

void Simulation::start_pass() {
  const std::size_t chunks = static_cast<std::size_t>(chunk_count(list_.slabs.count));
  if (head_done_capacity_ < chunks) {
    head_done_.reset(new std::atomic<std::int64_t>[chunks]);
    for (std::size_t k = 0; k < chunks; ++k) head_done_[k].store(-1, std::memory_order_relaxed);
    head_done_capacity_ = chunks;
  }
  ++pass_;
}

void Simulation::ensure_scratch() {
  const std::size_t threads = static_cast<std::size_t>(omp_get_max_threads());
  while (lane_scratch_.size() < threads) lane_scratch_.push_back(std::make_shared<lanes::LaneOut>());
}

void Simulation::compute_forces(bool kick, bool open) {
  ensure_scratch();
  start_pass();
#pragma omp parallel
  {
    if (tangential_pairs_) force_sweep<true>(kick, open);
    else force_sweep<false>(kick, open);
  }
  // Without wrap-around slab 0 has no slab before it: it was complete after its chunk's head.
  if (kick && !list_.slabs.wraps) kick_slab(0, false);
}

// Several steps in one sweep. A slab's next step needs only that slab and its
// neighbours to be done with the step before: once a slab has had its closing kick,
// nothing of that step reads it again. So each step ("level") follows the one before it
// about a slab behind, and a bed larger than the cache is streamed from memory once for
// all the levels (the slabs between the fronts stay in cache).
//
// Every level runs, chunk by chunk, the very operations of force_sweep: a chunk's head
// (open its first two slabs, the contacts of the first), its body (open the next slab,
// the contacts of this one, its kick), its tail (the contacts of its last slab, the kicks
// of that slab and of the next chunk's first). Within a level, a chunk's operations go in
// order and its tail comes after the next chunk's head; nothing else orders them (a
// chunk writes only into itself and the next chunk's first slab), so every particle
// receives its contributions in the order of single sweeps: the same bits. Across levels
// an operation waits only for the slabs it opens to have had the level before's kick.
// Each thread runs its chunks' operations as they become ready: one of the first level,
// then as many of the later ones as can follow, lowest chunk first. A thread's first
// chunk, whose first slab the previous chunk's tail kicks (on another thread, or at the
// end of a periodic sweep), starts its later levels only then; the others a slab behind.
// Flags (release/acquire, per pass): per slab the last level kicked, per chunk the last
// level whose head is done, as pass * 8 + level.
template <bool kT>
void Simulation::force_sweep_group(int levels) {
  const SlabLayout& L = list_.slabs;
  const int ns = L.count, nc = chunk_count(ns);
  const int threads = omp_get_num_threads(), me = omp_get_thread_num();
  const int c0 = static_cast<int>(static_cast<std::int64_t>(me) * nc / threads);
  const int c1 = static_cast<int>(static_cast<std::int64_t>(me + 1) * nc / threads);
  if (c0 >= c1) return;
  const std::int64_t base = pass_ * 8;
  std::atomic<std::int64_t>* kicked = group_flags_.get();
  std::atomic<std::int64_t>* headed = group_flags_.get() + ns;
  auto first = [&](int j) { return static_cast<int>(static_cast<std::int64_t>(j) * ns / nc); };
  auto at_least = [&](const std::atomic<std::int64_t>& f, int level) {
    return f.load(std::memory_order_acquire) >= base + level;
  };
  auto contacts = [&](int s) {
    slab_forces_lanes<kT>(s);
  };
  auto kick = [&](int s, int level) {
    kick_slab(s, level < levels);
    kicked[s].store(base + level, std::memory_order_release);
  };
  // A chunk's operations: 0 its head, 1 .. m its body (slab first + op), m + 1 its tail.
  int op[kMaxStepsPerSweep + 1][kMaxChunks] = {};
  int lowest[kMaxStepsPerSweep + 1];
  for (int l = 1; l <= levels; ++l) lowest[l] = c0;
  // Runs the next operation of chunk j at level l if it is ready; false if not (or done).
  auto advance = [&](int l, int j) {
    const int b = first(j), e = first(j + 1), m = e - b - 2;
    int& k = op[l][j - c0];
    if (k == 0) {
      if (l > 1 && !(at_least(kicked[b], l - 1) && at_least(kicked[b + 1], l - 1))) return false;
      open_slab(b);
      open_slab(b + 1);
      contacts(b);
      if (b == 0 && !L.wraps) kick(0, l);  // without wrap-around slab 0 is complete now
      headed[j].store(base + l, std::memory_order_release);
    } else if (k <= m) {
      const int s = b + k;
      if (l > 1 && !at_least(kicked[s + 1], l - 1)) return false;
      open_slab(s + 1);
      contacts(s);
      kick(s, l);
    } else if (k == m + 1) {
      const int s = e - 1, next = L.next(s);
      const int owner = next < 0 ? -1 : (next == 0 ? 0 : j + 1);
      if (owner >= 0 && !at_least(headed[owner], l)) return false;
      contacts(s);
      kick(s, l);
      if (owner >= 0) kick(next, l);
    } else {
      return false;
    }
    if (++k == m + 2 && lowest[l] == j) {
      while (lowest[l] < c1 && op[l][lowest[l] - c0] == first(lowest[l] + 1) - first(lowest[l])) ++lowest[l];
    }
    return true;
  };
  // While the first level is under way, the later ones keep to the chunks at its front
  // (the one it is in and the one before, whose tail waits for its head): a chunk left
  // behind (the thread's first, waiting for another thread's tail) is caught up after,
  // so that the first level, which the other threads wait for, is not held up by it.
  auto first_ready = [&](int l) {
    const int from = l == 1 || lowest[1] >= c1 ? lowest[l] : std::max(lowest[l], lowest[1] - 1);
    for (int j = from; j < c1; ++j)
      if (advance(l, j)) return true;
    return false;
  };
  for (int spins = 0; lowest[levels] < c1;) {
    bool moved = first_ready(1);
    for (int l = 2; l <= levels; ++l)
      while (first_ready(l)) moved = true;
    if (moved) {
      spins = 0;
    } else if (++spins < 4096) {
      _mm_pause();
    } else {
      std::this_thread::yield();
    }
  }
}

namespace {
int& group_setting() {
  static int steps = 0;  // 0: automatic (Simulation::run)
  return steps;
}
}  // namespace

int Simulation::steps_per_sweep() { return group_setting(); }
void Simulation::set_steps_per_sweep(int steps) { group_setting() = std::clamp(steps, 0, kMaxStepsPerSweep); }

// Whether the lists are sure to hold for the next `levels` steps, so that they can share
// one sweep. After the last closing kicks, slab_reach_ bounds every particle's distance
// from its list position after the next drift; each drift after it moves a particle by
// dt |v + dt (a_1 + ... )|, the accelerations of the steps between not known yet. Asked
// for: that the bound plus (levels - 1) dt times the slab's largest drift speed leave a
// margin of a quarter of the half skin, and of ten times what the last step's largest
// acceleration would add over those drifts. A largest acceleration growing tenfold from
// one step to the next would be a blow-up; should a particle still pass half the skin,
// its kick records it (late_lists).
bool Simulation::group_fits(int levels) const {
  const int ns = list_.slabs.count;
  if (levels < 2 || rebuild_due_ || ns < 4 || skin_abs_ <= 0) return false;
  const double dt = config_.dt, half_skin = 0.5 * skin_abs_, later = levels - 1;
  double amax = 0;
  for (const double a : slab_accel_) amax = amax > a ? amax : a;
  const double margin = std::max(0.25 * half_skin, 10.0 * dt * dt * amax * later * (later + 1) / 2);
  for (int k = 0; k < ns; ++k)
    if (!(slab_reach_[k] + later * dt * slab_speed_[k] + margin < 0.999 * half_skin)) return false;  // inf, NaN too
  return true;
}

void Simulation::step_group(int levels) {
  ensure_scratch();
  ++pass_;
  const std::size_t flags = static_cast<std::size_t>(list_.slabs.count + chunk_count(list_.slabs.count));
  if (group_flags_capacity_ < flags) {
    group_flags_.reset(new std::atomic<std::int64_t>[flags]);
    group_flags_capacity_ = flags;
  }
  for (std::size_t k = 0; k < flags; ++k) group_flags_[k].store(-1, std::memory_order_relaxed);
#pragma omp parallel
  {
    if (tangential_pairs_) force_sweep_group<true>(levels);
    else force_sweep_group<false>(levels);
  }
  bool late = false;
  for (char& f : late_list_) {
    late = late || f;
    f = 0;
  }
  late_lists_ += late;
  grouped_steps_ += levels;
  decide_rebuild();
  step_ += levels;
}

// Automatic: groups of 3 where the bed streams from memory every step (its particles and
// lists well over an L3, 32 MiB here; 3 against 2 and 4, docs/performance.md). A bed
// that stays in cache gains nothing from them and would pay the threads' waits where a
// group ends (a thread's first chunk has its later steps last): the 8k settle on 2
// threads took 20.2 s in groups of 3 against 18.2 s.
constexpr std::size_t kGroupFromBytes = std::size_t{48} << 20;
constexpr int kAutoStepsPerSweep = 3;

void Simulation::run(std::int64_t steps) {
  int most = group_setting();
  if (most == 0) {
    const std::size_t streamed =
        list_.bytes() + state_.size() * sizeof(double) * ParticleState::double_array_names().size();
    most = streamed > kGroupFromBytes ? kAutoStepsPerSweep : 1;
  }
  for (std::int64_t k = 0; k < steps;) {
    int levels = static_cast<int>(std::min<std::int64_t>(steps - k, most));
    while (levels >= 2 && !group_fits(levels)) --levels;
    if (levels >= 2) step_group(levels);
    else step();
    k += std::max(levels, 1);
  }
}

// One velocity-Verlet step. The previous step's closing kicks found where this step's
// drift takes every particle (kick_slab), so whether the lists still hold is known
// before it starts: if they do, the whole step is one parallel region (one
// synchronisation at its end; threads meet only where their runs of chunks touch), the
// drift done slab by slab inside the sweep; if not, the particles are kicked and drifted,
// re-sorted and re-listed, then the force pass runs.
void Simulation::step() {
  const double dt = config_.dt, h = 0.5 * dt;
  if (rebuild_due_) {
    const std::size_t n = state_.size();
    const std::size_t chunk = 4096;
#pragma omp parallel for schedule(static)
    for (std::size_t a = 0; a < n; a += chunk)
      open_range<false>(static_cast<std::uint32_t>(a), static_cast<std::uint32_t>(std::min(n, a + chunk)), dt, h);
    build_lists(false);
    ++rebuilds_;
    compute_forces(true);
  } else {
    compute_forces(true, true);
  }
  decide_rebuild();
  ++step_;
}

Diagnostics Simulation::diagnostics() const {
  const ParticleState& s = state_;
  const std::size_t n = s.size();
  const double g = config_.gravity;
  auto mass = [&](std::size_t i) { return 1.0 / s.inv_mass[i]; };
  const double ke_t = ordered_sum(n, [&](std::size_t i) {
    return 0.5 * mass(i) * (s.vx[i] * s.vx[i] + s.vy[i] * s.vy[i] + s.vz[i] * s.vz[i]);
  });
  const double ke_r = ordered_sum(n, [&](std::size_t i) {
    return 0.5 / s.inv_inertia[i] * (s.wx[i] * s.wx[i] + s.wy[i] * s.wy[i] + s.wz[i] * s.wz[i]);
  });
  const double pe = ordered_sum(n, [&](std::size_t i) { return mass(i) * g * s.z[i]; });
  auto speed = [&](std::size_t i) {
    return std::sqrt(s.vx[i] * s.vx[i] + s.vy[i] * s.vy[i] + s.vz[i] * s.vz[i]);
  };
  const double mean_speed = n ? ordered_sum(n, speed) / n : 0.0;
  double max_speed = 0, top = 0;
  std::vector<double> tops(n);
  for (std::size_t i = 0; i < n; ++i) {
    max_speed = std::max(max_speed, speed(i));
    tops[i] = s.z[i] + s.radius[i];
    top = std::max(top, tops[i]);
  }
  double top99 = 0;
  if (n) {
    const std::size_t k = static_cast<std::size_t>(std::floor(0.99 * (n - 1)));
    std::nth_element(tops.begin(), tops.begin() + k, tops.end());
    top99 = tops[k];
  }
  const double solid = ordered_sum(n, [&](std::size_t i) {
    return 4.0 / 3.0 * M_PI * s.radius[i] * s.radius[i] * s.radius[i];
  });
  const double area = config_.domain.size_x * config_.domain.size_y;

  // Contacts in touch and stored elastic energies (from the last force pass).
  const PairMaterial& pm = pair_params_.material;
  const PairMaterial& wm = wall_params_.material;
  auto elastic = [](const PairMaterial& m, const ContactHistory& h, double r_star, bool normal) {
    return normal ? normal_elastic_energy(m, r_star, h.overlap_prev)
                  : tangential_elastic_energy(m, r_star, h.overlap_prev, h.spring);
  };
  const ContactList& L = list_;
  auto r_star_pair = [&](std::size_t i, std::size_t p) {
    const double ri = s.radius[i], rj = s.radius[L.partner[p]];
    return ri * rj / (ri + rj);
  };
  // Sums over each particle's own contacts, then over particles in a fixed order.
  auto contact_sum = [&](bool normal) {
    return ordered_sum(n, [&](std::size_t i) {
      double e = 0;
      for (std::uint32_t p = L.row[i]; p < L.row[i + 1]; ++p) e += elastic(pm, L.history.get(p), r_star_pair(i, p), normal);
      for (std::uint32_t p = L.wall_row[i]; p < L.wall_row[i + 1]; ++p)
        e += elastic(wm, L.wall_history.get(p), s.radius[i], normal);
      return e;
    });
  };
  const std::size_t np = L.size(), nw = L.wall.size();
  const double el_n = contact_sum(true);
  const double el_t = contact_sum(false);
  std::size_t contacts = 0, wall_contacts = 0;
  double max_overlap = 0;
  for (std::size_t p = 0; p < np; ++p) {
    const double d = L.history.overlap[p];
    if (d > 0) {
      ++contacts;
      max_overlap = std::max(max_overlap, d);
    }
  }
  double ground_force = 0;
  for (std::size_t p = 0; p < nw; ++p) {
    const double d = L.wall_history.overlap[p];
    if (d > 0) {
      ++wall_contacts;
      max_overlap = std::max(max_overlap, d);
      if (L.wall[p] == 0) ground_force -= L.wall_history.fz[p];  // the last force on the wall
    }
  }
  const double d_n = ordered_sum(n, [&](std::size_t i) { return s.diss_normal[i]; });
  const double d_t = ordered_sum(n, [&](std::size_t i) { return s.diss_tangential[i]; });
  const double d_s = ordered_sum(n, [&](std::size_t i) { return s.diss_slip[i]; });
  const double d_k = ordered_sum(n, [&](std::size_t i) { return s.diss_stiffness[i]; });
  const double d_r = ordered_sum(n, [&](std::size_t i) { return s.diss_rolling[i]; });
  const double weight = ordered_sum(n, [&](std::size_t i) { return mass(i) * g; });

  const double total = ke_t + ke_r + pe + el_n + el_t;
  const double dissipated = d_n + d_t + d_s + d_k + d_r;
  const double residual = total + dissipated - initial_energy_;
  const double r_mean = n ? ordered_sum(n, [&](std::size_t i) { return s.radius[i]; }) / n : 0.0;

  Diagnostics out;
  out.values = {
      {"time", time()},
      {"step", static_cast<double>(step_)},
      {"kinetic_energy_translational", ke_t},
      {"kinetic_energy_rotational", ke_r},
      {"kinetic_energy", ke_t + ke_r},
      {"potential_energy", pe},
      {"elastic_energy_normal", el_n},
      {"elastic_energy_tangential", el_t},
      {"total_energy", total},
      {"mean_speed", mean_speed},
      {"max_speed", max_speed},
      {"bed_height_max", top},
      {"bed_height_p99", top99},
      {"packing_fraction", top > 0 ? solid / (area * top) : 0.0},
      {"packing_fraction_p99", top99 > 0 ? solid / (area * top99) : 0.0},
      {"contacts", static_cast<double>(contacts)},
      {"wall_contacts", static_cast<double>(wall_contacts)},
      {"coordination_number", n ? 2.0 * contacts / n : 0.0},
      {"max_overlap", max_overlap},
      {"max_overlap_relative", r_mean > 0 ? max_overlap / r_mean : 0.0},
      {"ground_force", ground_force},
      {"weight", weight},
      {"work_gravity", initial_potential_ - pe},
      {"dissipated_normal_damping", d_n},
      {"dissipated_tangential_damping", d_t},
      {"dissipated_friction_slip", d_s},
      {"dissipated_tangential_stiffness", d_k},
      {"dissipated_rolling", d_r},
      {"energy_residual", residual},
      {"energy_residual_relative", initial_energy_ != 0 ? residual / initial_energy_ : 0.0},
      {"neighbor_rebuilds", static_cast<double>(rebuilds_)},
      {"pairs_listed", static_cast<double>(np)},
  };
  return out;
}

StepTraffic Simulation::traffic() const {
  // Counted per pass; arrays a pass both reads and writes count twice. Partner data is
  // gathered from the owner's slab or the next one, both in cache, so it is not counted.
  const double n = static_cast<double>(state_.size()), np = static_cast<double>(list_.size()),
               nw = static_cast<double>(list_.wall.size());
  const bool t = torques_;
  const double hist = tangential_pairs_ ? 8 : 5;  // history doubles per contact
  StepTraffic tr;
  // Per slab of the sweep (force_sweep): opening kick and drift (x, v read and written, f
  // read and cleared, inv_mass; with torques w, t, inv_inertia likewise), radius, and the
  // list rows for the contacts; forces and torques the contacts add are in cache, and so
  // is the slab at its closing kick (its list positions are read only near a rebuild,
  // kick_slab), so they are not counted again. Dissipation: the lane pass books a group's
  // to one particle (nothing per particle).
  tr.bytes += n * 8 * ((3 + 3 + 3 + 1) + (3 + 3 + 3) + (t ? 7 + 6 : 0) + 1);
  tr.bytes += n * 8;
  // Per listed contact: partner and owner index, history read and written (lanes load and
  // store every listed contact's history; one apart and was apart keeps its zeros).
  tr.bytes += np * (4 + 4 + 16 * hist) + nw * (1 + 16 * hist);
  return tr;
}

std::size_t Simulation::bytes_held() const {
  std::size_t b = 0;
  for (auto* a : const_cast<ParticleState&>(state_).double_arrays()) b += a->capacity() * sizeof(double);
  b += state_.id.capacity() * 4;
  b += list_.bytes() + spare_.bytes();
  b += (order_.capacity() + old_to_new_.capacity() + list_scratch_.capacity()) * 4 + keys_.capacity() * 8;
  for (const auto& p : permute_buffer_) b += p.capacity() * 8;
  return b;
}

std::vector<double> Simulation::by_id(const std::vector<double>& a) const {
  std::vector<double> out(a.size());
  for (std::size_t i = 0; i < a.size(); ++i) out[state_.id[i]] = a[i];
  return out;
}

Simulation::Snapshot Simulation::snapshot() const {
  return Snapshot{step_, rebuilds_, initial_energy_, initial_potential_, state_, to_pair_list(list_),
                  to_wall_list(list_)};
}

Simulation Simulation::restore(const SimConfig& config, Snapshot snap) {
  Simulation sim(config);
  sim.step_ = snap.step;
  sim.rebuilds_ = snap.rebuilds;
  sim.initial_energy_ = snap.initial_energy;
  sim.initial_potential_ = snap.initial_potential;
  sim.state_ = std::move(snap.state);
  // Same lists as when the checkpoint was taken: built from the reference positions,
  // in the stored order, with the stored history carried over.
  sim.build_lists(true);
  transfer_history(snap.pairs, snap.walls, sim.list_);
  sim.predict_rebuild();
  return sim;
}

}  // namespace frazil
