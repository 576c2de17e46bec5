#include "frazil/landing_forecast.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <numeric>

namespace frazil {

double LandingForecast::in_bed_share_after(double since) const {
  if (particles == 0) return in_bed_share;
  const auto landed = std::upper_bound(landing_in.begin(), landing_in.end(), since) - landing_in.begin();
  return in_bed_share + static_cast<double>(landed) / static_cast<double>(particles);
}

double LandingForecast::mean_in_bed_share(double since, double horizon) const {
  if (horizon <= 0 || particles == 0) return in_bed_share_after(since);
  double in_bed_time = 0;  // summed over the landings: the time each spends in the bed within the horizon
  for (double t : landing_in) in_bed_time += std::clamp(horizon - (t - since), 0.0, horizon);
  return in_bed_share + in_bed_time / (horizon * static_cast<double>(particles));
}

LandingForecast forecast_landing(const ParticleState& s, const SimConfig& c, double packing_fraction) {
  LandingForecast f;
  const std::size_t n = s.size();
  f.particles = n;
  if (n == 0 || !c.domain.ground || c.gravity <= 0) return f;
  std::vector<std::uint32_t> order(n);
  std::iota(order.begin(), order.end(), 0u);
  std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
    return s.z[a] - s.radius[a] < s.z[b] - s.radius[b];
  });
  const double g = c.gravity;
  const double per_volume = 1.0 / (c.domain.size_x * c.domain.size_y * packing_fraction);
  double top = 0;  // m, the bed's top as the particles below make it
  std::size_t in_bed = 0;
  f.landing_in.reserve(n);
  for (std::uint32_t i : order) {
    const double r = s.radius[i];
    const double above = s.z[i] - r - top;  // of the particle's lowest point over the top
    if (above <= 2 * r) {
      ++in_bed;
    } else {
      const double v = s.vz[i];
      f.landing_in.push_back((v + std::sqrt(v * v + 2 * g * above)) / g);
    }
    top += 4.0 / 3.0 * std::numbers::pi * r * r * r * per_volume;
  }
  std::sort(f.landing_in.begin(), f.landing_in.end());
  f.in_bed_share = static_cast<double>(in_bed) / static_cast<double>(n);
  return f;
}

}  // namespace frazil
