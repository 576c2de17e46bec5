#pragma once
// Initial particles: the seed's grid cloud, or positions read from an HDF5 file.
#include "frazil/job.hpp"

namespace frazil {

// SplitMix-seeded xoshiro would do as well; mt19937_64 is what the schema documents.
// Uniform doubles are formed from the top 53 bits, so the cloud is the same on every
// platform and standard library.
ParticleInit insert_particles(const JobConfig& job);

// Checks that need the particles: inside the domain, no overlaps, dt below the stability
// limit, fits in memory. Throws JobError naming the field.
void check_particles(const JobConfig& job, const ParticleInit& init);

// Rough bytes a run of n particles needs (state, lists, history), for the memory check.
double estimated_bytes(std::size_t n);

}  // namespace frazil
