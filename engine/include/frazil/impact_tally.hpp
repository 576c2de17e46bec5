#pragma once
// The impact statistics of the open window (proto/impacts.json): the contacts first
// touched since the window was last closed, or since the start (the initial force pass
// included). Each thread counts the first touches it computes into a tally of its own;
// the window is their sum. Counts are integers, so the sum is the same for any thread
// count (impact_histogram.hpp).
#include <cstddef>
#include <vector>

#include "frazil/contact/impact_histogram.hpp"

namespace frazil {

class ImpactTally {
 public:
  // Room for `threads` threads' tallies; the counts so far are kept.
  void ensure_threads(std::size_t threads);
  // The tally thread `thread` counts into (each on cache lines of its own: ImpactCounts is
  // aligned to 64 bytes).
  ImpactCounts* of_thread(int thread) { return &tally_[thread]; }
  // The open window's counts, summed over the threads' tallies.
  ImpactCounts counts() const;
  void close_window();
  // Continues a window a checkpoint left open (Simulation::Snapshot::impacts), so that a
  // resumed run's next row is whole.
  void resume_window(const ImpactCounts& counted) { carry_ = counted; }

 private:
  std::vector<ImpactCounts> tally_;  // one per thread
  ImpactCounts carry_;               // what a restored checkpoint's open window had counted
};

}  // namespace frazil
