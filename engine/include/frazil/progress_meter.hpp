#pragma once
// Progress and ETA of a run. A settling run gets several times slower per step as the
// cloud lands and contacts form, so the ETA comes from the recent rate (exponentially
// weighted over about the last 30 s), not from the average since the start, which would
// promise far too early an end.
#include <algorithm>
#include <chrono>
#include <cstdint>

namespace frazil {

class ProgressMeter {
 public:
  using Clock = std::chrono::steady_clock;

  ProgressMeter(std::int64_t first_step, std::int64_t total_steps)
      : first_(first_step), total_(total_steps), last_step_(first_step), start_(Clock::now()), last_(start_) {}

  // Record that `step` has been reached; cheap enough to call every step.
  void update(std::int64_t step) {
    const auto now = Clock::now();
    const double dt = std::chrono::duration<double>(now - last_).count();
    if (dt < 0.5) return;
    const double rate = (step - last_step_) / dt;
    const double w = std::min(1.0, dt / 30.0);
    rate_ = rate_ > 0 ? (1 - w) * rate_ + w * rate : rate;
    last_ = now;
    last_step_ = step;
  }

  double fraction(std::int64_t step) const { return total_ > 0 ? double(step) / double(total_) : 1.0; }
  double elapsed_s() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }
  // Steps per second recently; before the first measurement, the average so far.
  double steps_per_s(std::int64_t step) const {
    if (rate_ > 0) return rate_;
    const double el = elapsed_s();
    return el > 0 ? (step - first_) / el : 0.0;
  }
  // Seconds left, or -1 while unknown.
  double eta_s(std::int64_t step) const {
    const double r = steps_per_s(step);
    return r > 0 ? (total_ - step) / r : -1.0;
  }

 private:
  std::int64_t first_, total_, last_step_;
  Clock::time_point start_, last_;
  double rate_ = 0;
};

}  // namespace frazil
