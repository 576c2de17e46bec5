#pragma once
// One DEM simulation: particle state, pair and wall lists, the contact law, and a
// velocity-Verlet integrator. Transport-free: writers (HDF5, checkpoints, publishers)
// observe it from outside on their own triggers.
#include <array>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "frazil/neighbor/pair_list.hpp"
#include "frazil/sim_config.hpp"
#include "frazil/state.hpp"

namespace frazil {

// Named scalar diagnostics, in a fixed order (physics.md section 7).
struct Diagnostics {
  std::vector<std::pair<std::string, double>> values;
  double get(const std::string& name) const;
};

// What the force pass leaves per contact for the gather: the force on the second body
// (the first receives the opposite), both torques, and the energy dissipated this step.
struct PairForce {
  Vec3 force_on_j, torque_i, torque_j;
  std::array<double, 5> dissipated{};  // normal, tangential damping, slip, stiffness, rolling
};

class Simulation {
 public:
  Simulation(const SimConfig& config, const ParticleInit& init);

  void step();
  void run(std::int64_t steps) { for (std::int64_t k = 0; k < steps; ++k) step(); }
  Diagnostics diagnostics() const;

  const SimConfig& config() const { return config_; }
  const ParticleState& state() const { return state_; }
  ParticleState& mutable_state() { return state_; }
  const PairList& pairs() const { return pairs_; }
  const WallList& walls() const { return walls_; }
  std::int64_t step_index() const { return step_; }
  double time() const { return static_cast<double>(step_) * config_.dt; }
  std::int64_t rebuilds() const { return rebuilds_; }
  double initial_energy() const { return initial_energy_; }

  // Forces a list rebuild (sort, wrap, new lists, history transfer) now.
  void rebuild();

  // Checkpoint support: every field needed to continue bitwise.
  struct Snapshot {
    std::int64_t step, rebuilds;
    double initial_energy, initial_potential;
    ParticleState state;
    PairList pairs;
    WallList walls;
  };
  Snapshot snapshot() const;
  static Simulation restore(const SimConfig& config, Snapshot snap);

  // Per-particle data in id order (for snapshots and frames): out[id] = a[index].
  std::vector<double> by_id(const std::vector<double>& a) const;

 private:
  Simulation(const SimConfig& config);
  void build_lists(bool sort_and_wrap);
  void compute_forces();

  SimConfig config_;
  ContactParams pair_params_, wall_params_;
  Material wall_material_;
  ParticleState state_;
  PairList pairs_;
  WallList walls_;
  std::vector<PairForce> pair_out_, wall_out_;
  double skin_abs_ = 0, r_max_ = 0;
  std::int64_t step_ = 0, rebuilds_ = 0;
  double initial_energy_ = 0, initial_potential_ = 0;
};

// A sum over [0, n) in chunks of fixed size, added in a fixed order: the same bits for
// any number of threads.
template <class F>
double ordered_sum(std::size_t n, F&& f);

}  // namespace frazil

#include "frazil/ordered_sum.hpp"
