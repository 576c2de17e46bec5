#pragma once
// Whether the neighbour lists still hold. The lists are built with a skin: they list
// every pair that can touch as long as no particle is more than half the skin from where
// they were built (its list position). Each slab's closing kick bounds how far its
// particles can be from their list positions after the next drift, the exact move is
// computed only near half the skin, and a rebuild is due when a move would pass it. The
// same bound says whether several steps may share one sweep (holds_for).
//
// The monitor keeps per slab the bound and the figures of its last kick; the moves
// themselves come from the caller (Simulation::kick_slab and predict_rebuild), with the
// very operations the next drift will do.
#include <cmath>
#include <vector>

namespace frazil {

class SkinMonitor {
 public:
  explicit SkinMonitor(double dt) : dt_(dt) {}

  // New lists of `slabs` slabs, built with a skin of `skin` (m): every particle at its
  // list position, its speeds unknown until the first closing kicks on these lists.
  void reset(int slabs, double skin);
  double skin() const { return skin_abs_; }

  // Slab `slab` has had its closing kick: `speed` is the largest speed of its next drift,
  // `accel` its largest acceleration. dt times the speed, summed over the steps since the
  // build, bounds how far any particle of the slab can be from its list position. Only
  // when the bound comes near half the skin is the exact move asked for (exact_move2():
  // the slab's largest squared move after the next drift, with the very operations the
  // drift will do, so the same bits and the same rebuilds as checking every step): the
  // list positions, three arrays otherwise read from memory once per step, are left
  // alone. steps_behind: later steps of a group have begun behind this one on these
  // lists, which holds_for promised would hold; a move past half the skin is recorded
  // (take_late).
  template <class ExactMove2>
  void kicked(int slab, double speed, double accel, bool steps_behind, ExactMove2&& exact_move2);
  // Every slab's exact next move (move2(k): slab k's largest squared move after the next
  // drift), after a force pass without kick, a forced rebuild or a restore: the start of
  // the bound kicked keeps (the next drift happens before the next kick adds to it).
  // Decides, too.
  template <class Move2>
  void predict(Move2&& move2);

  // Whether the next drift takes any particle more than half the skin from its list
  // position, from every slab's largest next move (the closing kicks', or predict's).
  void decide();
  bool rebuild_due() const { return rebuild_due_; }
  // Whether the lists are sure to hold for the next `levels` (2 or more) steps.
  bool holds_for(int levels) const;
  // Whether a slab was found late (kicked's steps_behind) since the last call.
  bool take_late();

 private:
  double dt_ = 0;
  double skin_abs_ = 0;  // SimConfig::skin times the largest radius
  // Per slab, the largest squared move from the list positions that the next drift will
  // give (from the closing kicks); rebuild_due_ when one passes half the skin.
  std::vector<double> slab_disp2_;
  // Per slab, a bound on how far its particles are from their list positions after the
  // next drift.
  std::vector<double> slab_reach_;
  // Per slab, from its last closing kick: the largest speed of its next drift and the
  // largest acceleration (infinite until the first kick on the current lists).
  std::vector<double> slab_speed_, slab_accel_;
  std::vector<char> late_list_;  // per slab: a step with later ones behind it found it past half the skin
  bool rebuild_due_ = false;
};

template <class ExactMove2>
void SkinMonitor::kicked(int slab, double speed, double accel, bool steps_behind, ExactMove2&& exact_move2) {
  double& reach = slab_reach_[slab];
  reach += dt_ * speed;
  slab_speed_[slab] = speed;
  slab_accel_[slab] = accel;
  // 0.999: the bound is exact arithmetic, and a drift rounds by some 1e-15 m; a million
  // drifts stay far inside the margin (0.4 um of a 0.4 mm half skin).
  const double half_skin = 0.5 * skin_abs_;
  slab_disp2_[slab] = reach < 0.999 * half_skin ? 0.0 : exact_move2();
  if (steps_behind && slab_disp2_[slab] > half_skin * half_skin) late_list_[slab] = 1;
}

template <class Move2>
void SkinMonitor::predict(Move2&& move2) {
  for (std::size_t k = 0; k < slab_disp2_.size(); ++k) {
    const double r2 = move2(static_cast<int>(k));
    slab_reach_[k] = std::sqrt(r2);
    slab_disp2_[k] = r2;
  }
  decide();
}

}  // namespace frazil
