// When steps share a sweep, and each pass's flags (sweep_schedule.hpp).
#include "frazil/sweep_schedule.hpp"

#include "frazil/skin_monitor.hpp"

namespace frazil {

namespace {

// Automatic: groups of 3 where the bed streams from memory every step (its particles and
// lists well over an L3; why 3, docs/performance.md, "Measurements behind the code"). A
// bed that stays in cache gains nothing from them and would pay the threads' waits where
// a group ends (a thread's first chunk has its later steps last).
constexpr std::size_t kGroupFromBytes = std::size_t{48} << 20;
constexpr int kAutoStepsPerSweep = 3;

}  // namespace

int SweepSchedule::most_levels(int steps_per_sweep, std::size_t streamed_bytes) {
  const int most = std::clamp(steps_per_sweep, 0, kMaxStepsPerSweep);
  if (most != 0) return most;
  return streamed_bytes > kGroupFromBytes ? kAutoStepsPerSweep : 1;
}

bool SweepSchedule::group_fits(int levels, int slabs, const SkinMonitor& skin) {
  return levels >= 2 && slabs >= 4 && skin.holds_for(levels);
}

void SweepSchedule::begin_pass(int slabs) {
  ++pass_;
  const std::size_t flags = static_cast<std::size_t>(slabs + chunk_count(slabs));
  if (group_flags_capacity_ < flags) {
    group_flags_.reset(new std::atomic<std::int64_t>[flags]);
    group_flags_capacity_ = flags;
  }
  for (std::size_t k = 0; k < flags; ++k) group_flags_[k].store(-1, std::memory_order_relaxed);
}

}  // namespace frazil
