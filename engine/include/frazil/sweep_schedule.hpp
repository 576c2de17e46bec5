#pragma once
// The order of the force pass's operations over the slabs and the threads: the schedule
// that makes the results the same for any thread count, and lets several steps share one
// sweep. What each operation does is the caller's (Simulation's slab_sweep.cpp: opening
// kick and drift, contacts, closing kick); the schedule only says when.
//
// The force pass is a sweep over the slabs. A slab writes only to itself and the next
// one (every listed pair is owned by its particle in the lower slab, contact_list.hpp),
// so sweeping slab by slab, "open the next slab, compute this slab's contacts, kick this
// slab" keeps two slabs in cache and completes every slab as soon as its contacts are
// done: a particle of slab s receives the contacts of slab s-1, then those of slab s.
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
// Each slab is opened right before the first contacts that read it (nothing earlier in
// the step reads it any more). Chunks of 2 slabs are the even/odd scheme this replaced
// (engine 760b448); longer chunks bring a slab back to the cache one slab after its drift
// instead of three (docs/performance.md).
//
// Several steps in one sweep. A slab's next step needs only that slab and its
// neighbours to be done with the step before: once a slab has had its closing kick,
// nothing of that step reads it again. So each step ("level") follows the one before it
// about a slab behind, and a bed larger than the cache is streamed from memory once for
// all the levels (the slabs between the fronts stay in cache). Every level runs, chunk
// by chunk, the operations of the single sweep. Within a level, a chunk's operations go
// in order and its tail comes after the next chunk's head; nothing else orders them (a
// chunk writes only into itself and the next chunk's first slab), so every particle
// receives its contributions in the order of single sweeps: the same bits. Across levels
// an operation waits only for the slabs it opens to have had the level before's kick.
#include <emmintrin.h>  // _mm_pause

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <thread>

#include "frazil/neighbor/contact_list.hpp"

namespace frazil {

class SkinMonitor;

class SweepSchedule {
 public:
  // The most steps one sweep runs (SimConfig::steps_per_sweep).
  static constexpr int kMaxStepsPerSweep = 4;
  // The chunks the sweep cuts `slabs` slabs into (threads take runs of chunks): a function
  // of the slab count only, so that the results do not depend on the threads. A chunk is
  // 2 slabs or more (its head opens two); up to 16 chunks let 16 threads work.
  static constexpr int kMaxChunks = 16;
  static int chunk_count(int slabs) { return std::max(1, std::min(slabs / 2, kMaxChunks)); }

  // How many steps run() may sweep at once: SimConfig::steps_per_sweep (clamped to
  // [0, kMaxStepsPerSweep]), or where that is 0 the automatic choice for a bed whose
  // particles and lists are `streamed_bytes`.
  static int most_levels(int steps_per_sweep, std::size_t streamed_bytes);
  // Whether the next `levels` steps may share one sweep over `slabs` slabs: 2 or more
  // steps, 4 slabs or more, and lists the skin monitor finds sure to hold for all.
  static bool group_fits(int levels, int slabs, const SkinMonitor& skin);

  // A new pass over `slabs` slabs, before its threads start: the flags reset.
  void begin_pass(int slabs);
  // Thread `me` of `threads`'s share of the pass, `levels` steps over the slabs `L`:
  // prepare(s) opens slab s (or only sets its forces), contacts(s) computes its contacts,
  // kick(s, steps_behind) gives it its closing kick (steps_behind: later levels follow).
  template <class Prepare, class Contacts, class Kick>
  void run_thread(const SlabLayout& L, int levels, int me, int threads, Prepare&& prepare, Contacts&& contacts,
                  Kick&& kick_slab);
  // A group of `levels` steps has run; late: a slab's lists were found late in it.
  void count_group(int levels, bool late) {
    late_lists_ += late;
    grouped_steps_ += levels;
  }
  std::int64_t late_lists() const { return late_lists_; }
  std::int64_t grouped_steps() const { return grouped_steps_; }

 private:
  // Per slab the last level kicked, per chunk the last level whose head is done, as
  // pass * 8 + level (release/acquire; begin_pass sets them to -1).
  std::unique_ptr<std::atomic<std::int64_t>[]> group_flags_;
  std::size_t group_flags_capacity_ = 0;
  std::int64_t pass_ = 0;
  std::int64_t late_lists_ = 0, grouped_steps_ = 0;
};

// Each thread runs its chunks' operations as they become ready: one of the first level,
// then as many of the later ones as can follow, lowest chunk first. A thread's first
// chunk, whose first slab the previous chunk's tail kicks (on another thread, or at the
// end of a periodic sweep), starts its later levels only then; the others a slab behind.
template <class Prepare, class Contacts, class Kick>
void SweepSchedule::run_thread(const SlabLayout& L, int levels, int me, int threads, Prepare&& prepare,
                               Contacts&& contacts, Kick&& kick_slab) {
  const int ns = L.count, nc = chunk_count(ns);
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
  auto kick = [&](int s, int level) {
    kick_slab(s, level < levels);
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

}  // namespace frazil
