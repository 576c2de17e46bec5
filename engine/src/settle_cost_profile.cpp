#include "frazil/settle_cost_profile.hpp"

#include <algorithm>
#include <cmath>

#include <nlohmann/json.hpp>

#include "frazil/build_info.hpp"
#include "frazil/job.hpp"

namespace frazil {

double SettleCostProfile::at(double steps) const {
  if (steps_done.size() < 2) return std::clamp(steps, 0.0, 1.0);
  const double s = std::clamp(steps, steps_done.front(), steps_done.back());
  const auto hi = std::upper_bound(steps_done.begin() + 1, steps_done.end() - 1, s) - steps_done.begin();
  const auto lo = hi - 1;
  const double w = (s - steps_done[lo]) / (steps_done[hi] - steps_done[lo]);
  return cost_done[lo] + w * (cost_done[hi] - cost_done[lo]);
}

std::optional<SettleCostProfile> SettleCostProfile::for_job(const JobConfig& job) {
  static const nlohmann::json doc = nlohmann::json::parse(settle_cost_profile_text());
  const double duration = doc.at("duration_s").get<double>();
  // The settle the profile was measured on: a cloud inserted here (not a packing or another
  // run's state, whose bed is already formed), falling onto a ground, over the same time.
  if (job.insertion.kind != InsertionSpec::Kind::grid_cloud || !job.sim.domain.ground || job.sim.gravity <= 0 ||
      std::abs(job.duration - duration) > 0.01 * duration)
    return std::nullopt;
  SettleCostProfile p;
  p.steps_done = doc.at("steps_done").get<std::vector<double>>();
  p.cost_done = doc.at("cost_done").at(job.sim.particle_material.friction > 0 ? "frictional" : "frictionless")
                    .get<std::vector<double>>();
  return p;
}

}  // namespace frazil
