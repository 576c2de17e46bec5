// Simulation's read-outs: the named diagnostics (physics.md section 7) and the bytes a
// step moves (StepTraffic). Every sum runs in a fixed order (ordered_sum), so the
// figures are the same for any thread count.
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "frazil/simulation.hpp"

namespace frazil {

double Diagnostics::get(const std::string& name) const {
  for (const auto& [k, v] : values)
    if (k == name) return v;
  throw std::out_of_range("no diagnostic named " + name);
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
      L.for_each_owned(static_cast<std::uint32_t>(i),
                       [&](std::uint32_t p) { e += elastic(pm, L.history.get(p), r_star_pair(i, p), normal); });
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
      if (L.wall[p] == Wall::ground) ground_force -= L.wall_history.fz[p];  // the last force on the wall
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
  out.impacts = impacts();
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
  // Per slab of the sweep (force_sweep_group): opening kick and drift (x, v read and written, f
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

}  // namespace frazil
