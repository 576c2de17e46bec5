#pragma once
// Initial particles: the seed's grid cloud, or positions read from an HDF5 file, and the
// checks a job must pass before anything is allocated for it (docs/engine.md, "Bounds").
#include "frazil/job.hpp"

namespace frazil {

// What a run costs in memory (docs/engine.md, "Bounds"): the particles with their contact
// lists, and the dense cell grid of the neighbour search, which grows with the domain's
// area and the particles' height, not with their number.
struct CostEstimate {
  double particles = 0;
  double cells_x = 1, cells_y = 1, cells_z = 1, cells = 1;
  double particle_bytes = 0, grid_bytes = 0;
  double total() const { return particle_bytes + grid_bytes; }
};
CostEstimate estimate_cost(double particles, const Domain& domain, double r_max, double z_extent);
// The grid cloud's cost, from the document alone (nothing drawn yet).
CostEstimate grid_cloud_cost(const JobConfig& job);
// Throws JobError unless the estimate fits in 80% of memory_bytes (0: this machine's
// physical memory) and the particle count in kMaxParticles.
void check_cost(const JobConfig& job, const CostEstimate& cost, double memory_bytes = 0);
double machine_memory_bytes();

// SplitMix-seeded xoshiro would do as well; mt19937_64 is what the schema documents.
// Uniform doubles are formed from the top 53 bits, so the cloud is the same on every
// platform and standard library. The cost is checked before the particles are made (an
// HDF5 file's shape is read before its data); HDF5 datasets must be stored in the file
// itself (no soft or external links, external storage or virtual datasets).
ParticleInit insert_particles(const JobConfig& job, double memory_bytes = 0);

// How far initial particles may overlap each other (a fraction of the smaller radius) or
// the ground and the walls (of the radius). A settled bed touches: its overlaps carry its
// weight, a few 1e-4 R (docs/job-reference.md, "Packings with contacts", has the figures),
// so 0.01 R passes them twentyfold and more. Why 0.01 R, from Hertz
// (physics.md sections 2 and 5): an overlap d stores 2/5 K d^{5/2}, for ice at 0.01 R
// the energy of a head-on impact at 4.4 m/s, past any impact of the seed's settle (free
// fall from 0.14 m: 1.7 m/s). Released, it is a collision whose contact time is 3.8
// Rayleigh times (the ratio goes as (d/R)^{-1/4} whatever the material), so the dt the
// Rayleigh time allows resolves it: the first steps are as stable as any later one. And
// the contact radius, sqrt(R* d) = 0.07 R, is still small beside R, where Hertz holds.
constexpr double kMaxInitialOverlap = 0.01;

// Checks that need the particles: finite numbers, inside the domain, the cost with the
// particles' real height, overlaps within kMaxInitialOverlap (the worst pair or
// particle named), dt below the stability limit. Throws JobError naming the field.
void check_particles(const JobConfig& job, const ParticleInit& init, double memory_bytes = 0);

// The job's initial particles, made and checked: every check that needs them, in the
// order run applies them. `run`, `validate` and the service's validator (`validate
// --batch`) all call this one function, so a job that validate passes is one that run
// starts (issue 30: validate passed a dt above the stability limit that run refused).
ParticleInit prepare_particles(const JobConfig& job, double memory_bytes = 0);

}  // namespace frazil
