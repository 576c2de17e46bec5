#pragma once
// The cell grid, and the plain pair and wall lists: the checkpoint's form of the contacts
// (ContactList, contact_list.hpp, is what the engine steps on) and the brute-force
// reference build_pairs (the insertion's overlap check and the list tests). Pairs are
// stored once (half list), in CSR order by their first particle.
#include <cstdint>
#include <vector>

#include "frazil/contact/geometry.hpp"
#include "frazil/sim_config.hpp"

namespace frazil {

// A uniform grid of cells at least `cutoff` wide over the particles' extent.
struct CellGrid {
  int nx = 1, ny = 1, nz = 1;
  double x0 = 0, y0 = 0, z0 = 0, wx = 1, wy = 1, wz = 1;
  bool periodic = true;
  std::int64_t count() const { return std::int64_t(nx) * ny * nz; }
};

struct PairList {
  std::vector<std::uint32_t> first, second;     // particle indices
  std::vector<std::uint32_t> row_start;         // N + 1, CSR by first
  std::vector<ContactHistory> history;
  std::size_t size() const { return first.size(); }
};

// The walls a particle can touch; the numbers are the checkpoint's (WallList::wall).
enum class Wall : std::uint8_t { ground = 0, x_low = 1, x_high = 2, y_low = 3, y_high = 4 };

// Wall contacts, as the checkpoint stores them (wall: Wall as its number).
struct WallList {
  std::vector<std::uint32_t> particle;
  std::vector<std::uint8_t> wall;
  std::vector<std::uint32_t> row_start;  // N + 1, CSR by particle
  std::vector<ContactHistory> history;
  std::size_t size() const { return particle.size(); }
};

CellGrid make_grid(const Domain& domain, double cutoff, const std::vector<double>& z);

// The one counting sort of the lists (cells, slab keys), stable: bucket k holds
// order[start[k] .. start[k + 1]) (start gets buckets + 1 entries); with order null only
// the bucket starts are made.
void counting_sort(const std::vector<std::int64_t>& key, std::int64_t buckets, std::vector<std::uint32_t>& start,
                   std::vector<std::uint32_t>* order);

// All pairs (i < j) with |x_j - x_i| < R_i + R_j + skin, minimum image where periodic.
// History is zero; see transfer_history.
PairList build_pairs(const CellGrid& grid, const Domain& domain, double skin,
                     const std::vector<double>& x, const std::vector<double>& y,
                     const std::vector<double>& z, const std::vector<double>& radius);

// Moves the history of contacts in touch from `old_list` (indices before a permutation)
// to `fresh`; old_to_new maps old particle indices to new ones. A pair whose orientation
// flips gets its vector history negated (the spring is the force on the second body).
void transfer_history(const PairList& old_list, const std::vector<std::uint32_t>& old_to_new,
                      PairList& fresh);

}  // namespace frazil
