#pragma once
// The physical set-up of a simulation, after validation (see job.hpp for the document).
#include <memory>

#include "frazil/contact/contact_law.hpp"
#include "frazil/simd.hpp"

namespace frazil {

enum class Sides { periodic, walls };

struct Domain {
  double size_x = 1, size_y = 1;  // footprint [0, size_x) x [0, size_y), m
  Sides sides = Sides::periodic;
  bool ground = true;             // the plane z = 0
};

struct SimConfig {
  Material particle_material;
  Material wall_material;
  RestitutionModel particle_restitution;
  RestitutionModel wall_restitution;
  double damping_b = 0.25;
  ForceRule rule = ForceRule::cut;
  TangentialModel tangential = TangentialModel::mindlin;
  double tangential_damping_ratio = 0;
  RollingModel rolling = RollingModel::none;
  double gravity = 9.81;   // m/s^2 in -z
  Domain domain;
  double dt = 5e-6;        // s
  double skin = 0.05;      // Verlet skin, fraction of the largest radius (sized by measurement: docs/performance.md)
  // Which instruction-set path runs the hot loops (simd.hpp): an engine option, not
  // physics; every path gives the same bits.
  SimdPath simd = SimdPath::automatic;
  // Most steps one sweep over the slabs may run (Simulation::run): 0 lets it choose (3 on
  // beds larger than the cache, else 1); the same bits for any value.
  int steps_per_sweep = 0;
};

struct CarriedContacts;  // contact_carry.hpp

// The initial particles, in id order.
struct ParticleInit {
  std::vector<double> x, y, z, vx, vy, vz, radius;
  std::vector<double> wx, wy, wz;  // optional: empty means zero
  // From a checkpoint (a branch): the contacts whose history the new run carries, by
  // these particles' indices; null (the usual case) when every contact starts fresh.
  std::shared_ptr<const CarriedContacts> contacts;
  std::size_t size() const { return x.size(); }
};

}  // namespace frazil
