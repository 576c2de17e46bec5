#pragma once
// Impact statistics per contact at first touch (proto/impacts.json, the one definition):
// each new contact's normal approach speed |v_n| and the e its restitution model chose,
// counted into histograms, particle-particle and particle-wall apart. Counts are integers,
// so a sum over threads in any order gives the same result: the statistics keep the
// engine's bitwise determinism (any thread count, path or resume).
#include <array>
#include <cstdint>

namespace frazil {

enum class ImpactKind : int { pair = 0, wall = 1 };
constexpr int kImpactKinds = 2;
// The kinds' names in proto/impacts.json ("kinds"), result.h5 and checkpoint.h5, by index.
constexpr const char* kImpactKindNames[kImpactKinds] = {"pair", "wall"};

// proto/impacts.json, hard-coded (engine/tests/test_impact_histogram.cpp compares them):
// speed edges 10^(-4 + k/10), k = 0..50, with an underflow column first and an overflow
// column last; restitution edges k/20, k = 0..20, e == 1 in the last bin.
constexpr int kImpactSpeedExponentMin = -4, kImpactSpeedExponentMax = 1, kImpactSpeedPerDecade = 10;
constexpr int kImpactSpeedBins = (kImpactSpeedExponentMax - kImpactSpeedExponentMin) * kImpactSpeedPerDecade;
constexpr int kImpactSpeedColumns = kImpactSpeedBins + 2;
constexpr int kImpactRestitutionBins = 20;

const std::array<double, kImpactSpeedBins + 1>& impact_speed_edges();
const std::array<double, kImpactRestitutionBins + 1>& impact_restitution_edges();
// The column of a speed: 0 below the first edge, k for edge[k-1] <= v < edge[k], the last
// at or above the last edge (NaN counts as underflow).
int impact_speed_column(double v);
// The bin of an e: k for edge[k] <= e < edge[k+1], clamped to [0, bins) (e == 1 in the last).
int impact_restitution_bin(double e);

// One set of histograms: a window's counts, a thread's tally, or a sum of them.
struct alignas(64) ImpactCounts {
  std::array<std::array<std::uint64_t, kImpactSpeedColumns>, kImpactKinds> speed{};
  std::array<std::array<std::uint64_t, kImpactRestitutionBins>, kImpactKinds> restitution{};

  // One new contact: |v_n| at first touch and the e chosen for it. Out of line: first
  // touches are rare, and the hot loops should carry only the call.
  void add(ImpactKind kind, double speed, double e);
  ImpactCounts& operator+=(const ImpactCounts& o);
  std::uint64_t total(ImpactKind kind) const;
  bool operator==(const ImpactCounts&) const = default;
};

}  // namespace frazil
