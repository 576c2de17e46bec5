// The force pass as a sweep over the slabs, one level (step) or several behind each other,
// on the threads: the schedule that makes the results the same for any thread count.
#include <immintrin.h>
#include <omp.h>

#include <algorithm>
#include <memory>
#include <thread>

#include "frazil/simulation.hpp"
#include "pair_lanes.hpp"

namespace frazil {

// The force pass as a sweep over the slabs. A slab writes only to itself and the next
// one (every listed pair is owned by its particle in the lower slab), so sweeping slab
// by slab, "open the next slab, compute this slab's contacts, kick this slab" keeps two
// slabs in cache and completes every slab as soon as its contacts are done: a particle
// of slab s receives the contacts of slab s-1, then those of slab s.
//
// For threads the slabs are cut into chunks, fixed by the slab count alone (never by the
// thread count). A chunk's first slab b is where two sweeps meet: the chunk's head
// (opening b and b+1, then the contacts of b) runs before the contacts of b-1 (the
// previous chunk's tail), so a particle of slab b receives the contacts of b, then those
// of b-1, under any schedule. Each thread takes a run of chunks and sweeps it: head,
// body (the plain sweep), the next chunk's head, this chunk's tail (the contacts of its
// last slab, then the closing kicks of that slab and of the next chunk's first). A tail
// whose next chunk belongs to another thread waits for that chunk's head (a flag set per
// pass; its thread did it first, so it is almost always long done). No two threads
// ever write the same particle at once, and every particle receives its contributions
// in an order fixed by the grid: the results are bitwise the same for any thread count.
//
// With open, each slab is given its opening half kick and drift right before the first
// contacts that read it (nothing earlier in the step reads it any more); without, its
// forces are only set to the weight. Chunks of 2 slabs are the even/odd scheme this
// replaced (engine 760b448); longer chunks bring a slab back to the cache one slab after
// its drift instead of three (docs/performance.md).
int Simulation::chunk_count(int slabs) {
  // A chunk is 2 slabs or more (its head opens two); up to 16 chunks let 16 threads work.
  return std::max(1, std::min(slabs / 2, kMaxChunks));
}

// One pass of the sweep: a group of one level (force_sweep_group), with or without the
// opening kicks and drifts (open; without, each slab's forces are set to the weight) and
// the closing kicks (kick).
void Simulation::compute_forces(bool kick, bool open) { sweep(1, open, kick); }

// Several steps in one sweep. A slab's next step needs only that slab and its
// neighbours to be done with the step before: once a slab has had its closing kick,
// nothing of that step reads it again. So each step ("level") follows the one before it
// about a slab behind, and a bed larger than the cache is streamed from memory once for
// all the levels (the slabs between the fronts stay in cache).
//
// Every level runs, chunk by chunk, the operations of the single sweep: a chunk's head
// (open its first two slabs, the contacts of the first), its body (open the next slab,
// the contacts of this one, its kick), its tail (the contacts of its last slab, the kicks
// of that slab and of the next chunk's first). Within a level, a chunk's operations go in
// order and its tail comes after the next chunk's head; nothing else orders them (a
// chunk writes only into itself and the next chunk's first slab), so every particle
// receives its contributions in the order of single sweeps: the same bits. Across levels
// an operation waits only for the slabs it opens to have had the level before's kick.
// Each thread runs its chunks' operations as they become ready: one of the first level,
// then as many of the later ones as can follow, lowest chunk first. A thread's first
// chunk, whose first slab the previous chunk's tail kicks (on another thread, or at the
// end of a periodic sweep), starts its later levels only then; the others a slab behind.
// Flags (release/acquire, per pass): per slab the last level kicked, per chunk the last
// level whose head is done, as pass * 8 + level.
template <bool kT>
void Simulation::force_sweep_group(int levels, bool open, bool kick_on) {
  const SlabLayout& L = list_.slabs;
  const int ns = L.count, nc = chunk_count(ns);
  const int threads = omp_get_num_threads(), me = omp_get_thread_num();
  const int c0 = static_cast<int>(static_cast<std::int64_t>(me) * nc / threads);
  const int c1 = static_cast<int>(static_cast<std::int64_t>(me + 1) * nc / threads);
  if (c0 >= c1) return;
  const std::int64_t base = pass_ * 8;
  std::atomic<std::int64_t>* kicked = group_flags_.get();
  std::atomic<std::int64_t>* headed = group_flags_.get() + ns;
  auto first = [&](int j) { return static_cast<int>(static_cast<std::int64_t>(j) * ns / nc); };
  auto at_least = [&](const std::atomic<std::int64_t>& f, int level) {
    return f.load(std::memory_order_acquire) >= base + level;
  };
  auto contacts = [&](int s) {
    slab_forces_lanes<kT>(s);
  };
  auto prepare = [&](int s) {
    if (open) open_slab(s);
    else init_forces(s);
  };
  auto kick = [&](int s, int level) {
    if (kick_on) kick_slab(s, level < levels);
    kicked[s].store(base + level, std::memory_order_release);
  };
  // A chunk's operations: 0 its head, 1 .. m its body (slab first + op), m + 1 its tail.
  int op[kMaxStepsPerSweep + 1][kMaxChunks] = {};
  int lowest[kMaxStepsPerSweep + 1];
  for (int l = 1; l <= levels; ++l) lowest[l] = c0;
  // Runs the next operation of chunk j at level l if it is ready; false if not (or done).
  auto advance = [&](int l, int j) {
    const int b = first(j), e = first(j + 1), m = e - b - 2;
    int& k = op[l][j - c0];
    if (k == 0) {
      if (l > 1 && !(at_least(kicked[b], l - 1) && at_least(kicked[b + 1], l - 1))) return false;
      prepare(b);
      if (b + 1 < e) prepare(b + 1);  // a one-slab chunk (a single slab) is all head
      contacts(b);
      if (b == 0 && !L.wraps) kick(0, l);  // without wrap-around slab 0 is complete now
      headed[j].store(base + l, std::memory_order_release);
    } else if (k <= m) {
      const int s = b + k;
      if (l > 1 && !at_least(kicked[s + 1], l - 1)) return false;
      prepare(s + 1);
      contacts(s);
      kick(s, l);
    } else if (k == m + 1) {
      const int s = e - 1, next = L.next(s);
      const int owner = next < 0 ? -1 : (next == 0 ? 0 : j + 1);
      if (owner >= 0 && !at_least(headed[owner], l)) return false;
      contacts(s);
      kick(s, l);
      if (owner >= 0) kick(next, l);
    } else {
      return false;
    }
    if (++k == m + 2 && lowest[l] == j) {
      while (lowest[l] < c1 && op[l][lowest[l] - c0] == first(lowest[l] + 1) - first(lowest[l])) ++lowest[l];
    }
    return true;
  };
  // While the first level is under way, the later ones keep to the chunks at its front
  // (the one it is in and the one before, whose tail waits for its head): a chunk left
  // behind (the thread's first, waiting for another thread's tail) is caught up after,
  // so that the first level, which the other threads wait for, is not held up by it.
  auto first_ready = [&](int l) {
    const int from = l == 1 || lowest[1] >= c1 ? lowest[l] : std::max(lowest[l], lowest[1] - 1);
    for (int j = from; j < c1; ++j)
      if (advance(l, j)) return true;
    return false;
  };
  for (int spins = 0; lowest[levels] < c1;) {
    bool moved = first_ready(1);
    for (int l = 2; l <= levels; ++l)
      while (first_ready(l)) moved = true;
    if (moved) {
      spins = 0;
    } else if (++spins < 4096) {
      _mm_pause();
    } else {
      std::this_thread::yield();
    }
  }
}

void Simulation::sweep(int levels, bool open, bool kick) {
  ensure_scratch();
  ++pass_;
  const std::size_t flags = static_cast<std::size_t>(list_.slabs.count + chunk_count(list_.slabs.count));
  if (group_flags_capacity_ < flags) {
    group_flags_.reset(new std::atomic<std::int64_t>[flags]);
    group_flags_capacity_ = flags;
  }
  for (std::size_t k = 0; k < flags; ++k) group_flags_[k].store(-1, std::memory_order_relaxed);
#pragma omp parallel
  {
    if (tangential_pairs_) force_sweep_group<true>(levels, open, kick);
    else force_sweep_group<false>(levels, open, kick);
  }
}

// Whether the next `levels` steps may share one sweep: the skin monitor finds the lists
// sure to hold for all of them.
bool Simulation::group_fits(int levels) const {
  return levels >= 2 && list_.slabs.count >= 4 && skin_.holds_for(levels);
}

void Simulation::step_group(int levels) {
  sweep(levels, true, true);
  late_lists_ += skin_.take_late();
  grouped_steps_ += levels;
  skin_.decide();
  step_ += levels;
}

}  // namespace frazil
