#pragma once
// The engine's own contact lists (docs/performance.md): particles sorted into slabs of
// cell columns along x, each listed pair owned by one particle of the lower slab, and
// the contact history stored as structure of arrays. A slab then writes forces only to
// itself and the next slab, so the force pass can sweep the slabs in order, threads
// taking runs of chunks fixed by the slab count (Simulation::force_sweep_group): no two
// threads write the same particle, and every particle receives its contributions in one
// fixed order whatever the number of threads.
#include <cstdint>
#include <vector>

#include "frazil/neighbor/pair_list.hpp"

namespace frazil {

// Contact history, structure of arrays (one entry per listed contact). The spring
// arrays stay empty when contacts have no tangential force.
struct HistoryArrays {
  std::vector<double> damping, overlap, fx, fy, fz, sx, sy, sz;
  void resize(std::size_t n, bool tangential);
  std::size_t size() const { return damping.size(); }
  ContactHistory get(std::size_t k) const {
    ContactHistory h;
    h.damping_coeff = damping[k];
    h.overlap_prev = overlap[k];
    h.force_prev = {fx[k], fy[k], fz[k]};
    if (!sx.empty()) h.spring = {sx[k], sy[k], sz[k]};
    return h;
  }
  void set(std::size_t k, const ContactHistory& h) {
    damping[k] = h.damping_coeff;
    overlap[k] = h.overlap_prev;
    fx[k] = h.force_prev.x; fy[k] = h.force_prev.y; fz[k] = h.force_prev.z;
    if (!sx.empty()) { sx[k] = h.spring.x; sy[k] = h.spring.y; sz[k] = h.spring.z; }
  }
  std::size_t bytes() const;
};

// Slabs: contiguous particle index ranges, one or more cell columns wide (>= cutoff).
// Periodic slabs come in an even number >= 4 (slab n-1 is next to slab 0), or there is a
// single slab.
struct SlabLayout {
  int count = 1;
  bool wraps = false;                   // slab count-1 is followed by slab 0
  std::vector<std::uint32_t> start;     // count + 1 particle indices
  std::vector<int> slab_of_column;      // cell column cx -> slab
  int next(int s) const { return s + 1 < count ? s + 1 : (wraps ? 0 : -1); }
};

// The listed pairs come in two parts, each in owner order: first the pairs in touch at
// the rebuild (at the list positions), then those only near (within the skin). row has
// 2N + 1 entries: particle i's touching pairs are [row[i], row[i + 1]), its near ones
// [row[N + i], row[N + i + 1]); a slab's pairs are one range in each part. Why: the lane
// pass runs groups of consecutive pairs, and a group skips the law only when none of its
// pairs touches. Mixed, a moving bed (two listed pairs per touching one) left almost no
// group idle; split, the near part's groups mostly are (docs/performance.md).
struct ContactList {
  SlabLayout slabs;
  std::vector<std::uint32_t> row;       // 2N + 1: the touching, then the near pairs owned by particle i
  std::vector<std::uint32_t> partner;   // per contact: the other particle
  std::vector<std::uint32_t> owner;     // per contact: its owner
  HistoryArrays history;
  std::vector<std::uint32_t> wall_row;  // N + 1: wall contacts of particle i
  std::vector<Wall> wall;               // per wall contact: which wall
  std::vector<std::uint32_t> wall_particle;  // per wall contact: its particle
  HistoryArrays wall_history;
  std::size_t size() const { return partner.size(); }
  std::size_t particles() const { return row.empty() ? 0 : (row.size() - 1) / 2; }
  // f(c) for every pair particle i owns: its touching ones, then its near ones.
  template <class F>
  void for_each_owned(std::uint32_t i, F&& f) const {
    const std::size_t n = particles();
    for (std::uint32_t c = row[i]; c < row[i + 1]; ++c) f(c);
    for (std::uint32_t c = row[n + i]; c < row[n + i + 1]; ++c) f(c);
  }
  std::size_t bytes() const;
};

// The cell grid for slab-ordered lists: make_grid's, with the number of cell columns
// (x) brought down to a multiple of 4 where there are 4 or more, so that every slab is one
// column and all slabs are equally wide (see make_slabs).
CellGrid make_slab_grid(const Domain& domain, double cutoff, const std::vector<double>& z);

// Slab layout for a grid; the sort key of a cell puts whole cell columns (x) together,
// then y, then z: key = (cx * ny + cy) * nz + cz.
SlabLayout make_slabs(const CellGrid& grid);
std::int64_t slab_key(const CellGrid& grid, double x, double y, double z);

// Counting sort by slab_key; new[k] = old[order[k]]. Also fills layout.start. Buffers
// are reused between calls.
void slab_sort_order(const CellGrid& grid, SlabLayout& layout, const std::vector<double>& x,
                     const std::vector<double>& y, const std::vector<double>& z,
                     std::vector<std::uint32_t>& order, std::vector<std::int64_t>& key_buffer);

// Builds the lists for particles already in slab order (positions x, y, z; the same
// pairs as build_pairs, each owned by its particle in the lower slab, within a slab by
// the lower index). History is zero.
void build_contact_list(const CellGrid& grid, const SlabLayout& layout, const Domain& domain, double skin,
                        const std::vector<double>& x, const std::vector<double>& y,
                        const std::vector<double>& z, const std::vector<double>& radius,
                        bool tangential, ContactList& out,
                        std::vector<std::uint32_t>* scratch = nullptr);  // kept between calls

// Carries the history of contacts in touch from `old_list` (particle indices before a
// permutation, old_to_new maps them) into `fresh`, negating the vector history where the
// owner changes.
void transfer_history(const ContactList& old_list, const std::vector<std::uint32_t>& old_to_new,
                      ContactList& fresh);
// The same from the checkpoint's pair and wall lists (indices already current).
void transfer_history(const PairList& pairs, const WallList& walls, ContactList& fresh);
// The checkpoint's form: pairs first < second with history oriented first -> second.
PairList to_pair_list(const ContactList& list);
WallList to_wall_list(const ContactList& list);

}  // namespace frazil
