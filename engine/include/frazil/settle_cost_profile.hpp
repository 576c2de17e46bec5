#pragma once
// The cost profile of the seed's settle (proto/settle_cost_profile.json): the share of its
// wall time behind a run once it has done a share of its steps. The free fall costs little,
// the forming bed most, and a bed that has landed still grows dearer as it consolidates,
// which neither the recent rate nor the landing forecast sees (issue 29: their ETA ran
// 25-40 % short over the second half of the reduced case). A run of the profile's kind (a
// grid cloud released over a ground at t = 0, run for the profile's duration) takes its ETA
// from it once a fifth of its cost is behind it: the time spent, scaled by the cost to come
// over the cost done (progress_meter.hpp). The demo's study estimate reads the same file.
#include <optional>
#include <vector>

namespace frazil {

struct JobConfig;

struct SettleCostProfile {
  std::vector<double> steps_done, cost_done;  // ascending, 0 to 1

  // The share of the cost behind a run that has done `steps` of its steps (linear between
  // the profile's points).
  double at(double steps) const;

  // The profile of the job's kind, with its friction (frictional or frictionless), or none
  // where the job is not a settle of the seed's kind.
  static std::optional<SettleCostProfile> for_job(const JobConfig& job);
};

}  // namespace frazil
