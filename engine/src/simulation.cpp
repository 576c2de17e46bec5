#include "frazil/simulation.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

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
  compute_forces();
  const Diagnostics d = diagnostics();
  initial_energy_ = d.get("total_energy");
  initial_potential_ = d.get("potential_energy");
}

void Simulation::build_lists(bool from_reference) {
  r_max_ = state_.size() ? *std::max_element(state_.radius.begin(), state_.radius.end()) : 0.0;
  skin_abs_ = config_.skin * r_max_;
  const double cutoff = 2 * r_max_ + skin_abs_;
  const std::size_t n = state_.size();
  std::vector<std::uint32_t> old_to_new(n);
  if (!from_reference) {
    const Domain& dom = config_.domain;
    if (dom.sides == Sides::periodic) {
#pragma omp parallel for schedule(static)
      for (std::size_t i = 0; i < n; ++i) {
        state_.x[i] -= dom.size_x * std::floor(state_.x[i] / dom.size_x);
        state_.y[i] -= dom.size_y * std::floor(state_.y[i] / dom.size_y);
        // floor can round a value just below 0 up to size: keep [0, size).
        if (state_.x[i] >= dom.size_x) state_.x[i] = 0;
        if (state_.y[i] >= dom.size_y) state_.y[i] = 0;
      }
    }
    const CellGrid grid = make_grid(dom, cutoff, state_.z);
    const std::vector<std::uint32_t> order = cell_sort_order(grid, state_.x, state_.y, state_.z);
    state_.permute(order);
    for (std::size_t k = 0; k < n; ++k) old_to_new[order[k]] = static_cast<std::uint32_t>(k);
    state_.x_ref = state_.x;
    state_.y_ref = state_.y;
    state_.z_ref = state_.z;
  } else {
    for (std::size_t k = 0; k < n; ++k) old_to_new[k] = static_cast<std::uint32_t>(k);
  }
  // Lists are built from the reference positions, so a restored checkpoint rebuilds the
  // very same lists.
  const CellGrid grid = make_grid(config_.domain, cutoff, state_.z_ref);
  PairList fresh = build_pairs(grid, config_.domain, skin_abs_, state_.x_ref, state_.y_ref,
                               state_.z_ref, state_.radius);
  transfer_history(pairs_, old_to_new, fresh);
  pairs_ = std::move(fresh);
  WallList fresh_walls = build_walls(config_.domain, skin_abs_, state_.x_ref, state_.y_ref,
                                     state_.z_ref, state_.radius);
  transfer_history(walls_, old_to_new, fresh_walls);
  walls_ = std::move(fresh_walls);
}

void Simulation::rebuild() {
  build_lists(false);
  ++rebuilds_;
}

void Simulation::compute_forces() {
  ParticleState& s = state_;
  const Domain& dom = config_.domain;
  const bool periodic = dom.sides == Sides::periodic;
  const double lx = dom.size_x, ly = dom.size_y, hx = 0.5 * lx, hy = 0.5 * ly;
  const double dt = config_.dt;
  const std::size_t np = pairs_.size();
  pair_out_.resize(np);
#pragma omp parallel for schedule(static)
  for (std::size_t p = 0; p < np; ++p) {
    const std::uint32_t i = pairs_.first[p], j = pairs_.second[p];
    ContactHistory& h = pairs_.history[p];
    double dx = s.x[j] - s.x[i], dy = s.y[j] - s.y[i];
    const double dz = s.z[j] - s.z[i];
    if (periodic) {
      if (dx > hx) dx -= lx; else if (dx < -hx) dx += lx;
      if (dy > hy) dy -= ly; else if (dy < -hy) dy += ly;
    }
    const double ri = s.radius[i], rj = s.radius[j], reach = ri + rj;
    const double r2 = dx * dx + dy * dy + dz * dz;
    PairForce& out = pair_out_[p];
    if (r2 >= reach * reach && h.overlap_prev <= 0) {  // apart, and was apart
      out = PairForce{};
      continue;
    }
    const double r = std::sqrt(r2);
    ContactGeometry g;
    g.n = {dx / r, dy / r, dz / r};
    g.overlap = reach - r;
    const Vec3 wi{s.wx[i], s.wy[i], s.wz[i]}, wj{s.wx[j], s.wy[j], s.wz[j]};
    g.v_rel = Vec3{s.vx[j] - s.vx[i], s.vy[j] - s.vy[i], s.vz[j] - s.vz[i]} - cross(rj * wj + ri * wi, g.n);
    g.v_n = dot(g.v_rel, g.n);
    g.w_rel = wi - wj;
    g.r_star = ri * rj / reach;
    g.m_star = 1.0 / (s.inv_mass[i] + s.inv_mass[j]);
    const ContactResult c = contact_force(pair_params_, g, h, dt);
    const Vec3 arm = cross(g.n, c.tangential);
    out.force_on_j = c.force_on_j;
    out.torque_i = -ri * arm + c.rolling_on_i;
    out.torque_j = -rj * arm - c.rolling_on_i;
    out.dissipated = {c.dissipated_normal, c.dissipated_tangential, c.dissipated_slip,
                      c.dissipated_stiffness, c.dissipated_rolling};
  }
  const std::size_t nw = walls_.size();
  wall_out_.resize(nw);
#pragma omp parallel for schedule(static)
  for (std::size_t p = 0; p < nw; ++p) {
    const std::uint32_t i = walls_.particle[p];
    ContactHistory& h = walls_.history[p];
    const double ri = s.radius[i];
    ContactGeometry g;
    wall_normal(walls_.wall[p], s.x[i], s.y[i], s.z[i], ri, dom, g.n, g.overlap);
    PairForce& out = wall_out_[p];
    if (g.overlap <= 0 && h.overlap_prev <= 0) {  // apart, and was apart
      out = PairForce{};
      continue;
    }
    const Vec3 wi{s.wx[i], s.wy[i], s.wz[i]};
    g.v_rel = Vec3{-s.vx[i], -s.vy[i], -s.vz[i]} - cross(ri * wi, g.n);
    g.v_n = dot(g.v_rel, g.n);
    g.w_rel = wi;
    g.r_star = ri;  // the wall: R -> inf, m -> inf
    g.m_star = 1.0 / s.inv_mass[i];
    const ContactResult c = contact_force(wall_params_, g, h, dt);
    out.force_on_j = c.force_on_j;
    out.torque_i = -ri * cross(g.n, c.tangential) + c.rolling_on_i;
    out.dissipated = {c.dissipated_normal, c.dissipated_tangential, c.dissipated_slip,
                      c.dissipated_stiffness, c.dissipated_rolling};
  }
  // Gather in a fixed order per particle: gravity, own pairs, pairs as second, walls.
  const std::size_t n = s.size();
  const double g = config_.gravity;
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) {
    Vec3 f{0, 0, -g / s.inv_mass[i]}, t{};
    std::array<double, 5> diss{};
    for (std::uint32_t p = pairs_.row_start[i]; p < pairs_.row_start[i + 1]; ++p) {
      const PairForce& o = pair_out_[p];
      f = f - o.force_on_j;
      t = t + o.torque_i;
      for (int k = 0; k < 5; ++k) diss[k] += o.dissipated[k];
    }
    for (std::uint32_t q = pairs_.col_start[i]; q < pairs_.col_start[i + 1]; ++q) {
      const PairForce& o = pair_out_[pairs_.col_pair[q]];
      f = f + o.force_on_j;
      t = t + o.torque_j;
    }
    for (std::uint32_t p = walls_.row_start[i]; p < walls_.row_start[i + 1]; ++p) {
      const PairForce& o = wall_out_[p];
      f = f - o.force_on_j;
      t = t + o.torque_i;
      for (int k = 0; k < 5; ++k) diss[k] += o.dissipated[k];
    }
    s.fx[i] = f.x; s.fy[i] = f.y; s.fz[i] = f.z;
    s.tx[i] = t.x; s.ty[i] = t.y; s.tz[i] = t.z;
    s.diss_normal[i] += diss[0];
    s.diss_tangential[i] += diss[1];
    s.diss_slip[i] += diss[2];
    s.diss_stiffness[i] += diss[3];
    s.diss_rolling[i] += diss[4];
  }
}

void Simulation::step() {
  ParticleState& s = state_;
  const std::size_t n = s.size();
  const double dt = config_.dt, h = 0.5 * dt;
  double max_disp2 = 0;
  // Half kick and drift, fused; track the largest move since the last list build.
#pragma omp parallel for schedule(static) reduction(max : max_disp2)
  for (std::size_t i = 0; i < n; ++i) {
    const double im = s.inv_mass[i], ii = s.inv_inertia[i];
    s.vx[i] += h * s.fx[i] * im;
    s.vy[i] += h * s.fy[i] * im;
    s.vz[i] += h * s.fz[i] * im;
    s.wx[i] += h * s.tx[i] * ii;
    s.wy[i] += h * s.ty[i] * ii;
    s.wz[i] += h * s.tz[i] * ii;
    s.x[i] += dt * s.vx[i];
    s.y[i] += dt * s.vy[i];
    s.z[i] += dt * s.vz[i];
    const double dx = s.x[i] - s.x_ref[i], dy = s.y[i] - s.y_ref[i], dz = s.z[i] - s.z_ref[i];
    max_disp2 = std::max(max_disp2, dx * dx + dy * dy + dz * dz);
  }
  const double half_skin = 0.5 * skin_abs_;
  if (max_disp2 > half_skin * half_skin) rebuild();
  compute_forces();
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) {
    const double im = s.inv_mass[i], ii = s.inv_inertia[i];
    s.vx[i] += h * s.fx[i] * im;
    s.vy[i] += h * s.fy[i] * im;
    s.vz[i] += h * s.fz[i] * im;
    s.wx[i] += h * s.tx[i] * ii;
    s.wy[i] += h * s.ty[i] * ii;
    s.wz[i] += h * s.tz[i] * ii;
  }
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
  auto r_star_pair = [&](std::size_t p) {
    const double ri = s.radius[pairs_.first[p]], rj = s.radius[pairs_.second[p]];
    return ri * rj / (ri + rj);
  };
  const std::size_t np = pairs_.size(), nw = walls_.size();
  const double el_n = ordered_sum(np, [&](std::size_t p) { return elastic(pm, pairs_.history[p], r_star_pair(p), true); }) +
                      ordered_sum(nw, [&](std::size_t p) { return elastic(wm, walls_.history[p], s.radius[walls_.particle[p]], true); });
  const double el_t = ordered_sum(np, [&](std::size_t p) { return elastic(pm, pairs_.history[p], r_star_pair(p), false); }) +
                      ordered_sum(nw, [&](std::size_t p) { return elastic(wm, walls_.history[p], s.radius[walls_.particle[p]], false); });
  std::size_t contacts = 0, wall_contacts = 0;
  double max_overlap = 0;
  for (std::size_t p = 0; p < np; ++p) {
    const double d = pairs_.history[p].overlap_prev;
    if (d > 0) {
      ++contacts;
      max_overlap = std::max(max_overlap, d);
    }
  }
  double ground_force = 0;
  for (std::size_t p = 0; p < nw; ++p) {
    const double d = walls_.history[p].overlap_prev;
    if (d > 0) {
      ++wall_contacts;
      max_overlap = std::max(max_overlap, d);
      if (walls_.wall[p] == 0 && p < wall_out_.size()) ground_force -= wall_out_[p].force_on_j.z;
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

std::vector<double> Simulation::by_id(const std::vector<double>& a) const {
  std::vector<double> out(a.size());
  for (std::size_t i = 0; i < a.size(); ++i) out[state_.id[i]] = a[i];
  return out;
}

Simulation::Snapshot Simulation::snapshot() const {
  return Snapshot{step_, rebuilds_, initial_energy_, initial_potential_, state_, pairs_, walls_};
}

Simulation Simulation::restore(const SimConfig& config, Snapshot snap) {
  Simulation sim(config);
  sim.step_ = snap.step;
  sim.rebuilds_ = snap.rebuilds;
  sim.initial_energy_ = snap.initial_energy;
  sim.initial_potential_ = snap.initial_potential;
  sim.state_ = std::move(snap.state);
  sim.pairs_ = std::move(snap.pairs);
  sim.walls_ = std::move(snap.walls);
  // Same lists as when the checkpoint was taken: built from the reference positions,
  // in the stored order, with the stored history carried over.
  sim.build_lists(true);
  return sim;
}

}  // namespace frazil
