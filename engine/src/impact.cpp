#include "frazil/impact.hpp"

#include <cmath>

#include "frazil/simulation.hpp"

namespace frazil {

ImpactResult run_impact(const ImpactSpec& spec) {
  const double r = spec.radius, v = spec.speed;
  const Material& mat = spec.material;
  const double m = mat.density * 4.0 / 3.0 * M_PI * r * r * r;
  const PairMaterial pm = mix(mat, spec.wall ? spec.wall_material : mat);
  const double m_star = spec.wall ? m : m / 2, r_star = spec.wall ? r : r / 2;
  const double k = hertz_stiffness(pm.e_star, r_star);

  ImpactResult out;
  // Hertz theory: d_max = (5 m* v^2 / 4K)^{2/5}, F_max = K d_max^{3/2}, and
  // t_c = 2 (m*/K)^{2/5} v^{-1/5} (5/4)^{2/5} (2/5) B(2/5, 1/2).
  out.hertz_max_overlap = std::pow(5 * m_star * v * v / (4 * k), 0.4);
  out.hertz_peak_force = k * std::pow(out.hertz_max_overlap, 1.5);
  const double beta = std::tgamma(0.4) * std::tgamma(0.5) / std::tgamma(0.9);
  out.hertz_contact_time = 2 * std::pow(m_star / k, 0.4) * std::pow(v, -0.2) * std::pow(1.25, 0.4) * 0.4 * beta;

  SimConfig c;
  c.particle_material = mat;
  c.wall_material = spec.wall_material;
  c.particle_restitution = spec.restitution;
  if (spec.elastic) {
    c.particle_restitution = RestitutionModel::parse({{"model", "constant"}, {"e", 1.0}});
  }
  c.wall_restitution = c.particle_restitution;
  c.damping_b = spec.damping_b;
  c.rule = spec.rule;
  c.tangential = spec.tangential_speed != 0 ? TangentialModel::mindlin : TangentialModel::none;
  c.gravity = 0;
  c.dt = out.hertz_contact_time / spec.steps_per_contact;
  c.skin = 0.5;
  c.domain.size_x = c.domain.size_y = 40 * r;
  c.domain.sides = Sides::periodic;
  c.domain.ground = spec.wall;
  out.dt = c.dt;
  out.e_target = c.particle_restitution(v);

  ParticleInit init;
  const double gap = 3 * v * c.dt;  // touch within a few steps
  const double mid = 20 * r;
  const double vt = spec.tangential_speed;
  if (spec.wall) {
    // Falls along -z onto the ground, sliding along +x.
    init.x = {mid}; init.y = {mid}; init.z = {r + gap};
    init.vx = {vt}; init.vy = {0}; init.vz = {-v};
    init.radius = {r};
  } else {
    // Approach along x, the second sphere sliding along +y relative to the first.
    init.x = {mid - r - gap / 2, mid + r + gap / 2}; init.y = {mid, mid}; init.z = {10 * r, 10 * r};
    init.vx = {v / 2, -v / 2}; init.vy = {-vt / 2, vt / 2}; init.vz = {0, 0};
    init.radius = {r, r};
  }
  Simulation sim(c, init);
  const ParticleState& s = sim.state();
  auto kinetic = [&] { return sim.diagnostics().get("kinetic_energy"); };
  const double ke0 = kinetic();
  bool touched = false;
  long touching_steps = 0;
  for (long n = 0; n < 100 * static_cast<long>(spec.steps_per_contact); ++n) {
    sim.step();
    double overlap = 0, force = 0;
    if (spec.wall) {
      overlap = r - s.z[0];
      force = std::fabs(s.fz[0]);
    } else {
      overlap = 2 * r - std::fabs(s.x[1] - s.x[0]);
      force = std::fabs(s.fx[0]);
    }
    if (overlap > 0) {
      touched = true;
      ++touching_steps;
      out.max_overlap = std::max(out.max_overlap, overlap);
      out.peak_force = std::max(out.peak_force, force);
    } else if (touched) {
      break;
    }
    out.steps = n + 1;
  }
  out.contact_time = touching_steps * c.dt;
  // Separation speeds, from the particles' own velocities (id order: index may change).
  const std::vector<double> vx = sim.by_id(s.vx), vy = sim.by_id(s.vy), vz = sim.by_id(s.vz);
  const std::vector<double> wx = sim.by_id(s.wx), wy = sim.by_id(s.wy), wz = sim.by_id(s.wz);
  if (spec.wall) {
    out.e_measured = vz[0] / v;
    // Contact point (at -r z) velocity: v + w x (-r z) -> x component v_x - r w_y.
    if (vt != 0) out.tangential_ratio = (vx[0] - r * wy[0]) / vt;
  } else {
    // Along the contact normal at separation: sliding turns the line of centres a little.
    const std::vector<double> px = sim.by_id(s.x), py = sim.by_id(s.y);
    const double dx = px[1] - px[0], dy = py[1] - py[0], len = std::hypot(dx, dy);
    const double nx = dx / len, ny = dy / len;
    out.e_measured = ((vx[1] - vx[0]) * nx + (vy[1] - vy[0]) * ny) / v;
    // Contact points at +r n (first) and -r n (second); tangential direction t = (-ny, nx).
    if (vt != 0) {
      const double u0x = vx[0] - r * wz[0] * ny, u0y = vy[0] + r * wz[0] * nx;
      const double u1x = vx[1] + r * wz[1] * ny, u1y = vy[1] - r * wz[1] * nx;
      out.tangential_ratio = (-(u1x - u0x) * ny + (u1y - u0y) * nx) / vt;
    }
  }
  (void)wx;
  out.energy_error = (kinetic() - ke0) / ke0;
  out.ledger_residual = sim.diagnostics().get("energy_residual_relative");
  return out;
}

}  // namespace frazil
