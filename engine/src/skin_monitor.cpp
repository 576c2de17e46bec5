// Whether the neighbour lists still hold: each slab's closing kick bounds how far its
// particles can be from their list positions after the next drift, the exact move is
// computed only near half the skin, and a rebuild is due when a move would pass it. Also
// whether several steps may share one sweep (group_fits).
#include <cmath>

#include "frazil/simulation.hpp"
#include "integration.hpp"

namespace frazil {

// Closing half kick of one slab, and whether the next step's drift can take one of its
// particles more than half the skin from where the lists were built, so that the next
// step knows before it starts whether its lists still hold and the drift can run inside
// the force pass. The kick returns the largest speed of that drift; dt times it, summed
// over the steps since the build, bounds how far any particle of the slab can be from
// its list position (slab_reach_). Only when the bound comes near half the skin is the
// exact move computed (with the very operations open_slab will do, so the same bits and
// the same rebuilds as checking every step): the list positions, three arrays otherwise
// read from memory once per step, are left alone.
void Simulation::kick_slab(int slab, bool steps_behind) {
  const double dt = config_.dt, h = 0.5 * dt;
  const std::uint32_t a = list_.slabs.start[slab], b = list_.slabs.start[slab + 1];
  const verlet::VerletArrays p = verlet_arrays();
  double& reach = slab_reach_[slab];
  double a2 = 0;
  const double speed = std::sqrt(verlet::kick_range(simd_, p, a, b, h, a2));
  reach += dt * speed;
  slab_speed_[slab] = speed;
  slab_accel_[slab] = std::sqrt(a2);
  // 0.999: the bound is exact arithmetic, and a drift rounds by some 1e-15 m; a million
  // drifts stay far inside the margin (0.4 um of a 0.4 mm half skin).
  const double half_skin = 0.5 * skin_abs_;
  slab_disp2_[slab] = reach < 0.999 * half_skin ? 0.0 : verlet::next_moves_range(simd_, p, a, b, dt, h);
  // Later steps of a group have begun behind this one on the lists of this build, which
  // group_fits promised would hold. Record where the promise failed.
  if (steps_behind && slab_disp2_[slab] > half_skin * half_skin) late_list_[slab] = 1;
}

// Whether the next step's drift takes any particle more than half the skin from where
// the lists were built (after a force pass without kick, a forced rebuild or a restore),
// and how far it takes each slab's particles: the start of the bound kick_slab keeps
// (the next drift happens before the next kick adds to it).
void Simulation::predict_rebuild() {
  const double dt = config_.dt, h = 0.5 * dt;
  const verlet::VerletArrays p = verlet_arrays();
  for (int k = 0; k < list_.slabs.count; ++k) {
    const double r2 = verlet::next_moves_range(simd_, p, list_.slabs.start[k], list_.slabs.start[k + 1], dt, h);
    slab_reach_[static_cast<std::size_t>(k)] = std::sqrt(r2);
    slab_disp2_[static_cast<std::size_t>(k)] = r2;
  }
  decide_rebuild();
}

// From every slab's largest next move (slab_disp2_: the closing kicks', or predict_rebuild's).
void Simulation::decide_rebuild() {
  const double half_skin = 0.5 * skin_abs_;
  double d2max = 0;
  for (const double d2 : slab_disp2_) d2max = d2max > d2 ? d2max : d2;
  rebuild_due_ = d2max > half_skin * half_skin;
}

// Whether the lists are sure to hold for the next `levels` steps, so that they can share
// one sweep. After the last closing kicks, slab_reach_ bounds every particle's distance
// from its list position after the next drift; each drift after it moves a particle by
// dt |v + dt (a_1 + ... )|, the accelerations of the steps between not known yet. Asked
// for: that the bound plus (levels - 1) dt times the slab's largest drift speed leave a
// margin of a quarter of the half skin, and of ten times what the last step's largest
// acceleration would add over those drifts. A largest acceleration growing tenfold from
// one step to the next would be a blow-up; should a particle still pass half the skin,
// its kick records it (late_lists).
bool Simulation::group_fits(int levels) const {
  const int ns = list_.slabs.count;
  if (levels < 2 || rebuild_due_ || ns < 4 || skin_abs_ <= 0) return false;
  const double dt = config_.dt, half_skin = 0.5 * skin_abs_, later = levels - 1;
  double amax = 0;
  for (const double a : slab_accel_) amax = amax > a ? amax : a;
  const double margin = std::max(0.25 * half_skin, 10.0 * dt * dt * amax * later * (later + 1) / 2);
  for (int k = 0; k < ns; ++k)
    if (!(slab_reach_[k] + later * dt * slab_speed_[k] + margin < 0.999 * half_skin)) return false;  // inf, NaN too
  return true;
}

}  // namespace frazil
