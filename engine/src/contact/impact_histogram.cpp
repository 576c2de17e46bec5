#include "frazil/contact/impact_histogram.hpp"

#include <algorithm>
#include <cmath>

namespace frazil {

// The edges as proto/impacts.json states them, computed as frazil_proto.impacts computes
// them (libm pow of the same double argument), so both sides hold the same doubles.
const std::array<double, kImpactSpeedBins + 1>& impact_speed_edges() {
  static const std::array<double, kImpactSpeedBins + 1> edges = [] {
    std::array<double, kImpactSpeedBins + 1> e{};
    for (int k = 0; k <= kImpactSpeedBins; ++k)
      e[k] = std::pow(10.0, kImpactSpeedExponentMin + k / static_cast<double>(kImpactSpeedPerDecade));
    return e;
  }();
  return edges;
}

const std::array<double, kImpactRestitutionBins + 1>& impact_restitution_edges() {
  static const std::array<double, kImpactRestitutionBins + 1> edges = [] {
    std::array<double, kImpactRestitutionBins + 1> e{};
    const double lo = 0.0, hi = 1.0;
    for (int k = 0; k <= kImpactRestitutionBins; ++k) e[k] = lo + (hi - lo) * k / kImpactRestitutionBins;
    return e;
  }();
  return edges;
}

int impact_speed_column(double v) {
  if (!(v >= 0)) return 0;  // NaN
  const auto& e = impact_speed_edges();
  return static_cast<int>(std::upper_bound(e.begin(), e.end(), v) - e.begin());
}

int impact_restitution_bin(double x) {
  if (!(x >= 0)) return 0;
  const auto& e = impact_restitution_edges();
  const int k = static_cast<int>(std::upper_bound(e.begin(), e.end(), x) - e.begin()) - 1;
  return std::clamp(k, 0, kImpactRestitutionBins - 1);
}

void ImpactCounts::add(ImpactKind kind, double v, double e) {
  const int k = static_cast<int>(kind);
  ++speed[k][impact_speed_column(v)];
  ++restitution[k][impact_restitution_bin(e)];
}

ImpactCounts& ImpactCounts::operator+=(const ImpactCounts& o) {
  for (int k = 0; k < kImpactKinds; ++k) {
    for (int c = 0; c < kImpactSpeedColumns; ++c) speed[k][c] += o.speed[k][c];
    for (int c = 0; c < kImpactRestitutionBins; ++c) restitution[k][c] += o.restitution[k][c];
  }
  return *this;
}

std::uint64_t ImpactCounts::total(ImpactKind kind) const {
  std::uint64_t n = 0;
  for (std::uint64_t c : speed[static_cast<int>(kind)]) n += c;
  return n;
}

}  // namespace frazil
