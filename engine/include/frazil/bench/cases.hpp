#pragma once
// Named throughput cases for `frazil-engine bench` (docs/performance.md): the paper's
// dilute grid cloud, a dense settled bed, the whole 8,000-particle settle, and a
// scaling series, each built in memory (no LIGGGHTS needed).
#include <cstdint>
#include <string>
#include <vector>

#include "frazil/sim_config.hpp"

namespace frazil::bench {

// A periodic bed (or cloud) read from or written to HDF5: `positions` (N x 3),
// `radii` (N), optional `velocities` (N x 3), attribute `box` (xlo xhi ylo yhi zlo zhi).
struct Bed {
  ParticleInit particles;
  double size_x = 0, size_y = 0;
};
Bed read_bed(const std::string& path);
void write_bed(const std::string& path, const Bed& bed, const std::string& description);
// The bed tiled tx x ty times over a tx * size_x by ty * size_y footprint, at rest, or
// with_velocities with each copy's velocities those of the bed.
Bed tile(const Bed& bed, int tx, int ty, bool with_velocities = false);

struct CaseOptions {
  std::string input;     // HDF5 bed/cloud to start from instead of the built-in state
  std::string bed;       // the settled 8,000-sphere bed the dense cases tile
  bool liggghts = false; // match LIGGGHTS's model: keep the normal force, damp the spring
  std::int64_t steps = -1;
};

struct Case {
  std::string name, what;
  SimConfig config;
  ParticleInit init;
  std::int64_t steps = 0;
};

// Case names; every base case also exists as NAME-frictionless.
const std::vector<std::string>& case_names();
// Throws std::invalid_argument for an unknown name, std::runtime_error when an input
// file is missing or unreadable.
Case make_case(const std::string& name, const CaseOptions& opt);
// The default location of the settled bed: bench/data/settle8k_bed.h5 found from the
// working directory or above the executable; empty if none is found.
std::string default_bed_path();

// Process memory: peak resident set (VmHWM) and a reset of it (clear_refs 5).
std::size_t peak_rss_bytes();
void reset_peak_rss();

// STREAM-style triad a = b + s c over three arrays of `bytes_per_array`, best of `reps`,
// with `threads` OpenMP threads; returns bytes per second (24 B moved per element,
// write-allocate not counted).
double triad_bandwidth(int threads, std::size_t bytes_per_array, int reps);

}  // namespace frazil::bench
