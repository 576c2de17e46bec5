// The lists' skin check (skin_monitor.hpp): when a rebuild is due, and whether several
// steps may share one sweep.
#include "frazil/skin_monitor.hpp"

#include <algorithm>
#include <limits>

namespace frazil {

void SkinMonitor::reset(int slabs, double skin) {
  skin_abs_ = skin;
  const auto n = static_cast<std::size_t>(slabs);
  slab_disp2_.assign(n, 0.0);
  slab_reach_.assign(n, 0.0);  // x = x_ref, or predict sets it
  // Unknown until the first closing kicks on these lists: no step pairs before them.
  slab_speed_.assign(n, std::numeric_limits<double>::infinity());
  slab_accel_.assign(n, std::numeric_limits<double>::infinity());
  late_list_.assign(n, 0);
}

void SkinMonitor::decide() {
  const double half_skin = 0.5 * skin_abs_;
  double d2max = 0;
  for (const double d2 : slab_disp2_) d2max = d2max > d2 ? d2max : d2;
  rebuild_due_ = d2max > half_skin * half_skin;
}

// After the last closing kicks, slab_reach_ bounds every particle's distance from its
// list position after the next drift; each drift after it moves a particle by
// dt |v + dt (a_1 + ... )|, the accelerations of the steps between not known yet. Asked
// for: that the bound plus (levels - 1) dt times the slab's largest drift speed leave a
// margin of a quarter of the half skin, and of ten times what the last step's largest
// acceleration would add over those drifts. A largest acceleration growing tenfold from
// one step to the next would be a blow-up; should a particle still pass half the skin,
// its kick records it (take_late).
bool SkinMonitor::holds_for(int levels) const {
  if (rebuild_due_ || skin_abs_ <= 0) return false;
  const double dt = dt_, half_skin = 0.5 * skin_abs_, later = levels - 1;
  double amax = 0;
  for (const double a : slab_accel_) amax = amax > a ? amax : a;
  const double margin = std::max(0.25 * half_skin, 10.0 * dt * dt * amax * later * (later + 1) / 2);
  for (std::size_t k = 0; k < slab_reach_.size(); ++k)
    if (!(slab_reach_[k] + later * dt * slab_speed_[k] + margin < 0.999 * half_skin)) return false;  // inf, NaN too
  return true;
}

bool SkinMonitor::take_late() {
  bool late = false;
  for (char& f : late_list_) {
    late = late || f;
    f = 0;
  }
  return late;
}

}  // namespace frazil
