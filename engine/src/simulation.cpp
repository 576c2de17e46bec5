#include "frazil/simulation.hpp"

#include <immintrin.h>
#include <omp.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <thread>

#include "frazil/contact_carry.hpp"
#include "integration.hpp"
#include "pair_lanes.hpp"

namespace frazil {

namespace {

ContactParams make_params(const SimConfig& c, const Material& a, const Material& b,
                          const RestitutionModel& restitution) {
  ContactParams p;
  p.material = mix(a, b);
  p.damping.b = c.damping_b;
  p.rule = c.rule;
  p.cor = &CorTable::get(c.damping_b, c.rule);
  p.restitution = restitution;
  p.tangential = c.tangential;
  p.tangential_damping_ratio = c.tangential_damping_ratio;
  p.rolling = c.rolling;
  return p;
}

}  // namespace

Simulation::Simulation(const SimConfig& config) : config_(config), skin_(config.dt) {
  pair_params_ = make_params(config_, config_.particle_material, config_.particle_material,
                             config_.particle_restitution);
  wall_params_ = make_params(config_, config_.particle_material, config_.wall_material,
                             config_.wall_restitution);
  tangential_pairs_ = has_tangential(pair_params_);
  tangential_walls_ = has_tangential(wall_params_);
  torques_ = tangential_pairs_ || tangential_walls_ || config_.rolling == RollingModel::constant_torque;
  simd_ = simd_resolve(config_.simd);
}

Simulation::Simulation(const SimConfig& config, const ParticleInit& init) : Simulation(config) {
  const std::size_t n = init.size();
  state_.resize(n);
  const double rho = config_.particle_material.density;
  for (std::size_t i = 0; i < n; ++i) {
    state_.id[i] = static_cast<std::uint32_t>(i);
    state_.x[i] = init.x[i];
    state_.y[i] = init.y[i];
    state_.z[i] = init.z[i];
    state_.vx[i] = init.vx[i];
    state_.vy[i] = init.vy[i];
    state_.vz[i] = init.vz[i];
    if (!init.wx.empty()) {
      state_.wx[i] = init.wx[i];
      state_.wy[i] = init.wy[i];
      state_.wz[i] = init.wz[i];
    }
    const double r = init.radius[i];
    const double m = rho * 4.0 / 3.0 * M_PI * r * r * r;
    state_.radius[i] = r;
    state_.inv_mass[i] = 1.0 / m;
    state_.inv_inertia[i] = 1.0 / (0.4 * m * r * r);
  }
  build_lists(false);
  if (init.contacts) {
    // A branch: the contacts that carry their history (contact_carry.hpp), from the
    // initial particles' indices to the sorted ones; the rest start fresh in the first
    // force pass (e chosen from their normal speed, counted in the first window).
    PairList pairs = init.contacts->pairs;
    WallList walls = init.contacts->walls;
    for (auto& i : pairs.first) i = old_to_new_[i];
    for (auto& i : pairs.second) i = old_to_new_[i];
    for (auto& i : walls.particle) i = old_to_new_[i];
    transfer_history(pairs, walls, list_);
  }
  compute_forces(false);
  predict_rebuild();
  const Diagnostics d = diagnostics();
  initial_energy_ = d.get("total_energy");
  initial_potential_ = d.get("potential_energy");
}

void Simulation::build_lists(bool from_reference) {
  ParticleState& s = state_;
  const double r_max = s.size() ? *std::max_element(s.radius.begin(), s.radius.end()) : 0.0;
  const double skin = config_.skin * r_max;
  const double cutoff = 2 * r_max + skin;
  const std::size_t n = s.size();
  const Domain& dom = config_.domain;
  old_to_new_.resize(n);
  if (!from_reference) {
    if (dom.sides == Sides::periodic) {
#pragma omp parallel for schedule(static)
      for (std::size_t i = 0; i < n; ++i) {
        s.x[i] -= dom.size_x * std::floor(s.x[i] / dom.size_x);
        s.y[i] -= dom.size_y * std::floor(s.y[i] / dom.size_y);
        // floor can round a value just below 0 up to size: keep [0, size).
        if (s.x[i] >= dom.size_x) s.x[i] = 0;
        if (s.y[i] >= dom.size_y) s.y[i] = 0;
      }
    }
  }
  // Lists are built from the reference positions, so a restored checkpoint (reference
  // positions already in slab order) rebuilds the very same lists. Sorting them again
  // finds the same grid, order and slab bounds: the positions are the same, only permuted.
  const CellGrid grid = make_slab_grid(dom, cutoff, from_reference ? s.z_ref : s.z);
  SlabLayout layout = make_slabs(grid);
  if (!from_reference) {
    slab_sort_order(grid, layout, s.x, s.y, s.z, order_, keys_);
    s.permute(order_, permute_buffer_);
    for (std::size_t k = 0; k < n; ++k) old_to_new_[order_[k]] = static_cast<std::uint32_t>(k);
    s.x_ref = s.x;
    s.y_ref = s.y;
    s.z_ref = s.z;
  } else {
    slab_sort_order(grid, layout, s.x_ref, s.y_ref, s.z_ref, order_, keys_);  // only the slab bounds are used
    for (std::size_t k = 0; k < n; ++k) old_to_new_[k] = static_cast<std::uint32_t>(k);
  }
  build_contact_list(grid, layout, dom, skin, s.x_ref, s.y_ref, s.z_ref, s.radius,
                     tangential_pairs_ || tangential_walls_, spare_, &list_scratch_);
  transfer_history(list_, old_to_new_, spare_);
  std::swap(list_, spare_);
#if defined(__GLIBC__)
  // The lists grew (a bed forming): hand the freed blocks' pages back, so the resident
  // set is what is held, not what was held before (large arrays come from the heap).
  const std::size_t held = list_.bytes() + spare_.bytes();
  if (held > list_bytes_seen_) malloc_trim(0);
  list_bytes_seen_ = std::max(list_bytes_seen_, held);
#endif
  skin_.reset(list_.slabs.count, skin);
}

void Simulation::rebuild() {
  build_lists(false);
  ++rebuilds_;
  predict_rebuild();
}

void Simulation::ensure_scratch() {
  const std::size_t threads = static_cast<std::size_t>(omp_get_max_threads());
  while (lane_scratch_.size() < threads) lane_scratch_.push_back(std::make_shared<lanes::LaneOut>());
  while (wall_scratch_.size() < threads) wall_scratch_.push_back(std::make_shared<lanes::WallLanes>());
  impact_tally_.ensure_threads(threads);
}

void Simulation::set_steps_per_sweep(int steps) {
  config_.steps_per_sweep = std::clamp(steps, 0, kMaxStepsPerSweep);
}

void Simulation::run(std::int64_t steps) {
  const std::size_t streamed =
      list_.bytes() + state_.size() * sizeof(double) * ParticleState::double_array_names().size();
  const int most = SweepSchedule::most_levels(config_.steps_per_sweep, streamed);
  for (std::int64_t k = 0; k < steps;) {
    int levels = static_cast<int>(std::min<std::int64_t>(steps - k, most));
    while (levels >= 2 && !SweepSchedule::group_fits(levels, list_.slabs.count, skin_)) --levels;
    if (levels >= 2) step_group(levels);
    else step();
    k += std::max(levels, 1);
  }
}

// One velocity-Verlet step. The previous step's closing kicks found where this step's
// drift takes every particle (kick_slab), so whether the lists still hold is known
// before it starts: if they do, the whole step is one parallel region (one
// synchronisation at its end; threads meet only where their runs of chunks touch), the
// drift done slab by slab inside the sweep; if not, the particles are kicked and drifted,
// re-sorted and re-listed, then the force pass runs.
void Simulation::step() {
  const double dt = config_.dt, h = 0.5 * dt;
  if (skin_.rebuild_due()) {
    const std::size_t n = state_.size();
    const std::size_t chunk = 4096;
#pragma omp parallel for schedule(static)
    for (std::size_t a = 0; a < n; a += chunk)
      open_range<false>(static_cast<std::uint32_t>(a), static_cast<std::uint32_t>(std::min(n, a + chunk)), dt, h);
    build_lists(false);
    ++rebuilds_;
    compute_forces(true);
  } else {
    compute_forces(true, true);
  }
  skin_.decide();
  ++step_;
}

std::size_t Simulation::bytes_held() const {
  std::size_t b = 0;
  for (auto* a : const_cast<ParticleState&>(state_).double_arrays()) b += a->capacity() * sizeof(double);
  b += state_.id.capacity() * 4;
  b += list_.bytes() + spare_.bytes();
  b += (order_.capacity() + old_to_new_.capacity() + list_scratch_.capacity()) * 4 + keys_.capacity() * 8;
  for (const auto& p : permute_buffer_) b += p.capacity() * 8;
  return b;
}

std::vector<double> Simulation::by_id(const std::vector<double>& a) const {
  std::vector<double> out(a.size());
  for (std::size_t i = 0; i < a.size(); ++i) out[state_.id[i]] = a[i];
  return out;
}

Simulation::Snapshot Simulation::snapshot() const {
  return Snapshot{step_, rebuilds_, initial_energy_, initial_potential_, state_, to_pair_list(list_),
                  to_wall_list(list_), impacts()};
}

Simulation Simulation::restore(const SimConfig& config, Snapshot snap) {
  Simulation sim(config);
  sim.step_ = snap.step;
  sim.rebuilds_ = snap.rebuilds;
  sim.initial_energy_ = snap.initial_energy;
  sim.initial_potential_ = snap.initial_potential;
  sim.impact_tally_.resume_window(snap.impacts);
  sim.state_ = std::move(snap.state);
  // Same lists as when the checkpoint was taken: built from the reference positions,
  // in the stored order, with the stored history carried over.
  sim.build_lists(true);
  transfer_history(snap.pairs, snap.walls, sim.list_);
  sim.predict_rebuild();
  return sim;
}

}  // namespace frazil
