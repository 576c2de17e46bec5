#pragma once
// When the particles still in flight will have joined the bed, from free fall. A settling
// run costs several times more per step once the cloud has landed (contacts, their history,
// the lane passes; docs/performance.md), so the run's ETA needs to know when that happens:
// the rate measured while the cloud falls says nothing of it (docs/engine.md, "Progress and
// ETA").
#include <vector>

#include "frazil/sim_config.hpp"
#include "frazil/state.hpp"

namespace frazil {

struct LandingForecast {
  double in_bed_share = 1;            // particles in the bed now, share of all
  // Seconds (simulated) from now until each particle in flight reaches the bed, ascending;
  // each stands for 1/N of the particles.
  std::vector<double> landing_in;
  std::size_t particles = 0;

  // The share in the bed `since` seconds (simulated) after the forecast, and its mean over
  // the `horizon` seconds from then, each landing counted from its time on.
  double in_bed_share_after(double since) const;
  double mean_in_bed_share(double since, double horizon) const;
};

// The bed fills the footprint from the ground up at a packing fraction of about 0.6 (random
// loose packing of spheres; the paper's beds settle at 0.58-0.62: docs/paper-study.md).
// Taken from the lowest up, a particle is in the bed if it lies within a diameter of the
// bed's top as the particles below it make it; otherwise it flies ballistically to that top:
// z + v t - g t^2 / 2 = top. No ground or no gravity: nothing lands, everything counts as
// in the bed (the rate alone then says what is to come).
LandingForecast forecast_landing(const ParticleState& s, const SimConfig& c, double packing_fraction = 0.6);

}  // namespace frazil
