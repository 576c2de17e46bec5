#pragma once
// One collision, sphere-sphere or sphere-wall, run through the full engine (the same
// Simulation, lists and contact law as any job) and measured: the basis of the
// restitution, Hertz and oblique-impact checks (physics.md section 8, checks 1-3 and 5).
#include "frazil/sim_config.hpp"

namespace frazil {

struct ImpactSpec {
  double speed = 1.0;           // normal approach speed v0, m/s
  double tangential_speed = 0;  // oblique impacts: tangential speed of the contact point, m/s
  bool wall = false;            // sphere-wall instead of sphere-sphere
  double radius = 0.015;
  Material material;            // seed ice by default
  Material wall_material;
  RestitutionModel restitution; // constant 0.5 by default
  double damping_b = 0.25;
  ForceRule rule = ForceRule::cut;
  bool elastic = false;         // no damping at all (e = 1)
  double steps_per_contact = 2000;  // dt = Hertz contact time / this
};

struct ImpactResult {
  double e_target = 0, e_measured = 0;
  double contact_time = 0, max_overlap = 0, peak_force = 0;   // measured
  double hertz_contact_time = 0, hertz_max_overlap = 0, hertz_peak_force = 0;  // theory (elastic)
  double energy_error = 0;      // (KE after - KE before) / KE before, elastic runs
  double ledger_residual = 0;   // energy ledger residual / initial energy, any run
  double tangential_ratio = 0;  // contact-point tangential velocity after / before (oblique)
  double dt = 0;
  long steps = 0;
};

ImpactResult run_impact(const ImpactSpec& spec);

}  // namespace frazil
