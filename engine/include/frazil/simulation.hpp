#pragma once
// One DEM simulation: particle state, pair and wall lists, the contact law, and a
// velocity-Verlet integrator. Transport-free: writers (HDF5, checkpoints, publishers)
// observe it from outside on their own triggers. Its bookkeeping is in member objects of
// its own: whether the lists hold (SkinMonitor), the impact statistics (ImpactTally) and
// the order of the force pass's operations (SweepSchedule).
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "frazil/impact_tally.hpp"
#include "frazil/neighbor/contact_list.hpp"
#include "frazil/neighbor/pair_list.hpp"
#include "frazil/sim_config.hpp"
#include "frazil/skin_monitor.hpp"
#include "frazil/state.hpp"
#include "frazil/sweep_schedule.hpp"

namespace frazil {

namespace verlet {
struct VerletArrays;
}

// Named scalar diagnostics, in a fixed order (physics.md section 7), and the impact
// statistics of the window they close (proto/impacts.json).
struct Diagnostics {
  std::vector<std::pair<std::string, double>> values;
  // Contacts first touched since the last close_impact_window() (or the start).
  ImpactCounts impacts;
  double get(const std::string& name) const;
};

// Bytes one step (without a list rebuild) moves between memory and the cores, counted
// from the data layout: each array touched is counted once per pass that streams it
// (read, and again if written). Particle data gathered at random (a pair's j) is
// counted once per particle, as if the sorted order kept it in cache.
struct StepTraffic {
  double bytes = 0;
};

class Simulation {
 public:
  Simulation(const SimConfig& config, const ParticleInit& init);

  void step();
  // `steps` steps, bitwise the same as calling step() that many times. Where the lists
  // are sure to hold for the next few steps (group_fits), up to steps_per_sweep() of
  // them run in one sweep over the slabs (step_group), each a slab or so behind the one
  // before, so a bed larger than the cache comes from memory once per group of steps.
  void run(std::int64_t steps);
  Diagnostics diagnostics() const;
  StepTraffic traffic() const;
  // Impact statistics (proto/impacts.json): the contacts first touched since the window
  // was last closed (or since the start, the initial force pass included), summed over
  // the threads' tallies (integers: the same for any thread count). The run driver closes
  // a window at every diagnostics row.
  ImpactCounts impacts() const { return impact_tally_.counts(); }
  void close_impact_window() { impact_tally_.close_window(); }

  const SimConfig& config() const { return config_; }
  const ParticleState& state() const { return state_; }
  // The contact lists (slab order, owner -> partner) and their history.
  const ContactList& contacts() const { return list_; }
  // Bytes held by the particle state and the lists (capacities).
  std::size_t bytes_held() const;
  std::int64_t step_index() const { return step_; }
  double time() const { return static_cast<double>(step_) * config_.dt; }
  std::int64_t rebuilds() const { return rebuilds_; }
  // Groups of steps in one sweep in which a step before the last found a particle past
  // half the skin (the later steps' lists were then short of a touching pair at worst;
  // group_fits's margin makes this a tenfold jump of the largest acceleration within a
  // step or two). Zero in every run so far.
  std::int64_t late_lists() const { return schedule_.late_lists(); }
  std::int64_t grouped_steps() const { return schedule_.grouped_steps(); }  // steps run in groups
  double initial_energy() const { return initial_energy_; }
  double initial_potential() const { return initial_potential_; }

  // The instruction-set path this simulation's hot loops run on (SimConfig::simd resolved:
  // every path gives the same bits).
  SimdPath simd_path() const { return simd_; }
  // How many steps run() may sweep at once (SimConfig::steps_per_sweep, this simulation's
  // own): 0 lets it choose (3 on beds larger than the cache, else 1); 1 makes every step
  // its own sweep (the same bits).
  static constexpr int kMaxStepsPerSweep = SweepSchedule::kMaxStepsPerSweep;
  int steps_per_sweep() const { return config_.steps_per_sweep; }
  void set_steps_per_sweep(int steps);

  // The chunks the force sweep cuts `slabs` slabs into (threads take runs of chunks): a
  // function of the slab count only, so that the results do not depend on the threads.
  static constexpr int kMaxChunks = SweepSchedule::kMaxChunks;
  static int chunk_count(int slabs) { return SweepSchedule::chunk_count(slabs); }

  // Forces a list rebuild (sort, wrap, new lists, history transfer) now.
  void rebuild();

  // Checkpoint support: every field needed to continue bitwise.
  struct Snapshot {
    std::int64_t step, rebuilds;
    double initial_energy, initial_potential;
    ParticleState state;
    PairList pairs;
    WallList walls;
    ImpactCounts impacts;  // the open window's counts, so that a resumed run's next row is whole
  };
  Snapshot snapshot() const;
  static Simulation restore(const SimConfig& config, Snapshot snap);

  // Per-particle data in id order (for snapshots and frames): out[id] = a[index].
  std::vector<double> by_id(const std::vector<double>& a) const;

 private:
  Simulation(const SimConfig& config);
  void build_lists(bool from_reference);
  // The force pass; with open, each slab first gets its opening half kick and drift
  // (otherwise only its forces reset to the weight), with kick its closing half kick once
  // its forces are complete.
  void compute_forces(bool kick, bool open = false);
  // `levels` steps in one sweep over the slabs (run), every slab getting, in the same
  // order, exactly the operations that many single sweeps would give it; a single
  // sweep is a group of one level (compute_forces). open and kick: whether the slabs get
  // their opening kick and drift (else their forces are set to the weight) and their
  // closing kick.
  template <bool kTangential>
  void force_sweep_group(int levels, bool open, bool kick);
  void sweep(int levels, bool open, bool kick);
  void step_group(int levels);
  void ensure_scratch();
  template <bool kTangential>
  void slab_forces_lanes(int slab);
  // What one particle's own contacts add up to, before it goes into the particle arrays.
  struct OwnerSums {
    Vec3 f, t;
    double dn, dtg, dsl, dst, drl;
  };
  // The wall contacts of owners [a, e), in lanes (pair_lanes.hpp); dissipation into g.
  void wall_lanes(std::uint32_t a, std::uint32_t e, OwnerSums& g, ImpactCounts* impacts);
  void add_force(std::uint32_t i, const OwnerSums& acc);          // force and torque
  void add_dissipation(std::uint32_t i, const OwnerSums& acc);
  void init_forces(int slab);
  void kick_slab(int slab, bool steps_behind);
  void open_slab(int slab);
  template <bool kClear>
  void open_range(std::uint32_t first, std::uint32_t last, double dt, double half_dt);
  verlet::VerletArrays verlet_arrays();
  // Every slab's exact next move into the skin monitor (SkinMonitor::predict).
  void predict_rebuild();

  SimConfig config_;
  ContactParams pair_params_, wall_params_;
  bool tangential_pairs_ = false, tangential_walls_ = false, torques_ = false;
  ParticleState state_;
  ContactList list_, spare_;
  // Rebuild buffers, kept between rebuilds.
  std::vector<std::uint32_t> order_, old_to_new_;
  std::vector<std::int64_t> keys_;
  std::vector<std::vector<double>> permute_buffer_;  // one per thread
  std::vector<std::uint32_t> list_scratch_;
  std::size_t list_bytes_seen_ = 0;  // the lists' largest capacity so far
  SimdPath simd_ = SimdPath::scalar;
  std::vector<std::shared_ptr<void>> lane_scratch_;  // one lane buffer per thread
  std::vector<std::shared_ptr<void>> wall_scratch_;  // one wall lane buffer per thread
  ImpactTally impact_tally_;
  SkinMonitor skin_;  // whether the lists hold
  SweepSchedule schedule_;  // the order of the force pass's operations
  std::int64_t step_ = 0, rebuilds_ = 0;
  double initial_energy_ = 0, initial_potential_ = 0;
};

// A sum over [0, n) in chunks of fixed size, added in a fixed order: the same bits for
// any number of threads.
template <class F>
double ordered_sum(std::size_t n, F&& f);

}  // namespace frazil

#include "frazil/ordered_sum.hpp"
