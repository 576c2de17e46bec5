// The force pass: the operations the sweep schedule (sweep_schedule.hpp) runs on each
// slab, on the threads, one step or several behind each other.
#include <omp.h>

#include "frazil/simulation.hpp"

namespace frazil {

// One pass of the sweep: a group of one level (force_sweep_group), with or without the
// opening kicks and drifts (open; without, each slab's forces are set to the weight) and
// the closing kicks (kick).
void Simulation::compute_forces(bool kick, bool open) { sweep(1, open, kick); }

// With open, each slab is given its opening half kick and drift right before the first
// contacts that read it; without, its forces are only set to the weight.
template <bool kT>
void Simulation::force_sweep_group(int levels, bool open, bool kick_on) {
  const int threads = omp_get_num_threads(), me = omp_get_thread_num();
  schedule_.run_thread(
      list_.slabs, levels, me, threads,
      [&](int s) {
        if (open) open_slab(s);
        else init_forces(s);
      },
      [&](int s) { slab_forces_lanes<kT>(s); },
      [&](int s, bool steps_behind) {
        if (kick_on) kick_slab(s, steps_behind);
      });
}

void Simulation::sweep(int levels, bool open, bool kick) {
  ensure_scratch();
  schedule_.begin_pass(list_.slabs.count);
#pragma omp parallel
  {
    if (tangential_pairs_) force_sweep_group<true>(levels, open, kick);
    else force_sweep_group<false>(levels, open, kick);
  }
}

void Simulation::step_group(int levels) {
  sweep(levels, true, true);
  schedule_.count_group(levels, skin_.take_late());
  skin_.decide();
  step_ += levels;
}

}  // namespace frazil
