#include "frazil/impact_tally.hpp"

namespace frazil {

void ImpactTally::ensure_threads(std::size_t threads) {
  if (tally_.size() < threads) tally_.resize(threads);
}

ImpactCounts ImpactTally::counts() const {
  ImpactCounts sum = carry_;
  for (const ImpactCounts& t : tally_) sum += t;
  return sum;
}

void ImpactTally::close_window() {
  carry_ = ImpactCounts{};
  for (ImpactCounts& t : tally_) t = ImpactCounts{};
}

}  // namespace frazil
