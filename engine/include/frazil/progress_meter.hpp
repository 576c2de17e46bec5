#pragma once
// Progress and ETA of a run. A settling run gets several times slower per step as the
// cloud lands and contacts form (docs/engine.md, "Progress and ETA"): the ETA takes the
// recent cost of a step (exponentially weighted over the last 30 s, or a fifth of the run
// so far if shorter) and adds what the forecast landings (landing_forecast.hpp) will cost on
// top of it: a step with the whole cloud in the bed costs `slope` more than one with it all
// in flight, in proportion between. The slope comes from the run itself once
// the share in the bed has varied enough to fit it, before that from a prior: a step with
// the whole cloud in the bed costs about kBedCostRatio times one with it all in flight.
// A settle of the seed's kind has a measured cost profile (settle_cost_profile.hpp): once a
// fifth of its cost is behind it, its ETA is the time spent scaled by the profile's cost to
// come over its cost done since the start, which holds within 15 % over the second half of
// the recorded reduced settles where the forecast ran 25-40 % short.
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <optional>
#include <vector>

#include "frazil/landing_forecast.hpp"
#include "frazil/settle_cost_profile.hpp"

namespace frazil {

class ProgressMeter {
 public:
  using Clock = std::chrono::steady_clock;

  // Measured on the paper's settles (docs/engine.md): the cost of a step with the whole
  // cloud in the bed over that of one in flight, 8.7 at 135,000 spheres, 9.4 at 8,000 (one
  // thread), 5-6 over one in mid-flight, where list rebuilds come fastest.
  static constexpr double kBedCostRatio = 8.0;
  // The least spread of the in-bed share over the windows measured that fits the slope.
  static constexpr double kFitSpread = 0.3;
  // The share of the profile's cost behind the run from which the profile decides the ETA
  // (as the demo's study estimate does): before it, the time spent is mostly free fall,
  // a small base to scale from.
  static constexpr double kProfileFrom = 0.2;

  // dt: the time step (s), which turns landing times into steps; 0: no landing forecast.
  ProgressMeter(std::int64_t first_step, std::int64_t total_steps, double dt = 0, Clock::time_point start = Clock::now())
      : first_(first_step), total_(total_steps), last_step_(first_step), latest_step_(first_step), dt_(dt),
        start_(start), last_(start), latest_(start) {}

  // Record that `step` has been reached; cheap enough to call every step.
  void update(std::int64_t step) { update(step, Clock::now()); }
  void update(std::int64_t step, Clock::time_point now) {
    if (step > latest_step_) latest_step_ = step, latest_ = now;
    const double dt = std::chrono::duration<double>(now - last_).count();
    if (dt < 0.5 || step <= last_step_) return;
    const double cost = dt / static_cast<double>(step - last_step_);  // s per step, this window
    // Over the last 30 s, or a fifth of the run so far if that is shorter (at least 2 s):
    // a short run's rate would otherwise still be its first seconds' when it ends.
    const double elapsed = std::chrono::duration<double>(now - start_).count();
    const double w = std::min(1.0, dt / std::clamp(0.2 * elapsed, 2.0, 30.0));
    cost_ = cost_ > 0 ? (1 - w) * cost_ + w * cost : cost;
    if (have_landing_) {
      const double x = in_bed_share(step);
      fit_.add(x, cost);
    }
    last_ = now;
    last_step_ = step;
  }

  // The landing forecast made at `step`; worth refreshing every few seconds (wants_landing).
  void set_landing(std::int64_t step, LandingForecast f, Clock::time_point now = Clock::now()) {
    landing_ = std::move(f);
    landing_step_ = step;
    have_landing_ = dt_ > 0;
    last_landing_ = now;
  }
  // The run is a settle of the profile's kind (SettleCostProfile::for_job).
  void set_cost_profile(SettleCostProfile p) { profile_ = std::move(p); }

  bool wants_landing(Clock::time_point now = Clock::now()) const {
    return dt_ > 0 && (!have_landing_ || std::chrono::duration<double>(now - last_landing_).count() >= 5.0);
  }

  double fraction(std::int64_t step) const { return total_ > 0 ? double(step) / double(total_) : 1.0; }
  double elapsed_s() const { return std::chrono::duration<double>(Clock::now() - start_).count(); }
  // Steps per second recently; before the first measurement, the average so far.
  double steps_per_s(std::int64_t step) const {
    if (cost_ > 0) return 1.0 / cost_;
    const double el = elapsed_s();
    return el > 0 ? (step - first_) / el : 0.0;
  }
  // Seconds left, or -1 while unknown.
  double eta_s(std::int64_t step) const {
    const double r = steps_per_s(step);
    if (r <= 0) return -1.0;
    const double left = static_cast<double>(total_ - step);
    if (profile_ && left > 0) {
      // From the latest update: the time spent to it and its share of the profile's cost.
      const double reached = profile_->at(fraction(latest_step_));
      const double done = reached - profile_->at(fraction(first_));
      const double spent = std::chrono::duration<double>(latest_ - start_).count();
      if (done >= kProfileFrom && spent > 0) return spent * (1 - reached) / done;
    }
    const double now_cost = 1.0 / r;
    if (!have_landing_ || left <= 0) return left * now_cost;
    const double x = in_bed_share(step);
    const double to_come = mean_in_bed_share(step, left * dt_) - x;
    return left * (now_cost + bed_slope(now_cost, x) * std::max(0.0, to_come));
  }

  // Extra seconds per step that the whole cloud in the bed costs over it all in flight.
  double bed_slope(double now_cost, double x) const {
    if (fit_.spread() >= kFitSpread) return std::max(0.0, fit_.slope());
    // now_cost = air (1 + (ratio - 1) x): the air cost at this share, the slope from it.
    const double air = now_cost / (1 + (kBedCostRatio - 1) * x);
    return (kBedCostRatio - 1) * air;
  }

 private:
  // The in-bed share at `step` and its mean from there over `horizon` seconds, from the
  // forecast made at landing_step_.
  double since_landing(std::int64_t step) const { return static_cast<double>(step - landing_step_) * dt_; }
  double in_bed_share(std::int64_t step) const { return landing_.in_bed_share_after(since_landing(step)); }
  double mean_in_bed_share(std::int64_t step, double horizon) const {
    return landing_.mean_in_bed_share(since_landing(step), horizon);
  }

  // Least squares of cost per step against the in-bed share, over every window measured.
  struct LineFit {
    double n = 0, sx = 0, sy = 0, sxx = 0, sxy = 0, lo = 1, hi = 0;
    void add(double x, double y) {
      n += 1, sx += x, sy += y, sxx += x * x, sxy += x * y;
      lo = std::min(lo, x), hi = std::max(hi, x);
    }
    double spread() const { return n >= 3 ? hi - lo : 0.0; }
    double slope() const {
      const double var = n * sxx - sx * sx;
      return var > 0 ? (n * sxy - sx * sy) / var : 0.0;
    }
  };

  std::int64_t first_, total_, last_step_, latest_step_;
  double dt_;
  Clock::time_point start_, last_, latest_, last_landing_{};
  double cost_ = 0;  // s per step, recent
  LandingForecast landing_;
  std::int64_t landing_step_ = 0;
  bool have_landing_ = false;
  LineFit fit_;
  std::optional<SettleCostProfile> profile_;
};

}  // namespace frazil
