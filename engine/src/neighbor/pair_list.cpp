// The cell grid, the brute-force reference pair list and its history transfer
// (pair_list.hpp); the slab-ordered lists the engine steps on are in contact_list.cpp.
#include "frazil/neighbor/pair_list.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "cell_walk.hpp"

namespace frazil {

CellGrid make_grid(const Domain& domain, double cutoff, const std::vector<double>& z) {
  CellGrid g;
  g.periodic = domain.sides == Sides::periodic;
  double zmin = 0, zmax = 0;
  if (!z.empty()) {
    const auto [lo, hi] = std::minmax_element(z.begin(), z.end());
    zmin = *lo;
    zmax = *hi;
  }
  // Counted as doubles before any int is formed; check_cost (insertion.cpp) refuses such
  // jobs with a message long before, this only keeps a bad call from wrapping around.
  const double fx = std::floor(domain.size_x / cutoff), fy = std::floor(domain.size_y / cutoff);
  const double fz = std::floor((zmax - zmin) / cutoff) + 1;
  if (!(fx < 2147483647.0 && fy < 2147483647.0 && fz < 2147483647.0 && fx * fy * fz < 1e13))
    throw std::length_error("cell grid of " + std::to_string(fx) + " x " + std::to_string(fy) + " x " +
                            std::to_string(fz) + " cells");
  g.nx = std::max(1, static_cast<int>(fx));
  g.ny = std::max(1, static_cast<int>(fy));
  g.wx = domain.size_x / g.nx;
  g.wy = domain.size_y / g.ny;
  g.z0 = zmin;
  g.wz = cutoff;
  g.nz = static_cast<int>(fz);
  return g;
}

// Counting sort by key, stable: bucket k holds order[start[k] .. start[k + 1]) (start
// has buckets + 1 entries). With order null only the bucket starts are made.
void counting_sort(const std::vector<std::int64_t>& key, std::int64_t buckets, std::vector<std::uint32_t>& start,
                   std::vector<std::uint32_t>* order) {
  const std::size_t n = key.size();
  start.assign(static_cast<std::size_t>(buckets) + 1, 0);
  for (std::size_t i = 0; i < n; ++i) ++start[key[i] + 1];
  for (std::int64_t c = 0; c < buckets; ++c) start[c + 1] += start[c];
  if (!order) return;
  order->resize(n);
  std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
  for (std::size_t i = 0; i < n; ++i) (*order)[fill[key[i]]++] = static_cast<std::uint32_t>(i);
}


PairList build_pairs(const CellGrid& grid, const Domain& domain, double skin,
                     const std::vector<double>& x, const std::vector<double>& y,
                     const std::vector<double>& z, const std::vector<double>& radius) {
  const std::size_t n = x.size();
  // Bucket particles by cell (a counting sort of indices; stable).
  std::vector<std::int64_t> cell(n);
  for (std::size_t i = 0; i < n; ++i) cell[i] = cells::point_key(grid, x[i], y[i], z[i]);
  std::vector<std::uint32_t> cell_start, members;
  counting_sort(cell, grid.count(), cell_start, &members);
  const bool periodic = domain.sides == Sides::periodic;
  const double lx = domain.size_x, ly = domain.size_y, hx = 0.5 * lx, hy = 0.5 * ly;

  // Two passes over particles (count, then fill) so each row is built by one thread in
  // a fixed order: the list is the same for any number of threads.
  auto visit = [&](std::size_t i, auto&& emit) {
    std::int64_t nb[27];
    int tag[27];
    const int count = cells::neighbour_cells(grid, cells::cell_of_key(grid, cell[i]), [](int) { return 0; }, nb, tag);
    for (int k = 0; k < count; ++k) {
      for (std::uint32_t m = cell_start[nb[k]]; m < cell_start[nb[k] + 1]; ++m) {
        const std::uint32_t j = members[m];
        if (j <= i) continue;
        double dx = x[j] - x[i], dy = y[j] - y[i];
        const double dz = z[j] - z[i];
        if (periodic) {
          if (dx > hx) dx -= lx; else if (dx < -hx) dx += lx;
          if (dy > hy) dy -= ly; else if (dy < -hy) dy += ly;
        }
        const double reach = radius[i] + radius[j] + skin;
        if (dx * dx + dy * dy + dz * dz < reach * reach) emit(j);
      }
    }
  };
  PairList list;
  list.row_start.assign(n + 1, 0);
#pragma omp parallel for schedule(dynamic, 256)
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t count = 0;
    visit(i, [&](std::uint32_t) { ++count; });
    list.row_start[i + 1] = count;
  }
  for (std::size_t i = 0; i < n; ++i) list.row_start[i + 1] += list.row_start[i];
  const std::size_t np = list.row_start[n];
  list.first.resize(np);
  list.second.resize(np);
  list.history.assign(np, ContactHistory{});
#pragma omp parallel for schedule(dynamic, 256)
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t at = list.row_start[i];
    visit(i, [&](std::uint32_t j) {
      list.first[at] = static_cast<std::uint32_t>(i);
      list.second[at] = j;
      ++at;
    });
  }
  return list;
}

void transfer_history(const PairList& old_list, const std::vector<std::uint32_t>& old_to_new,
                      PairList& fresh) {
  const std::size_t np = old_list.size();
#pragma omp parallel for schedule(static)
  for (std::size_t p = 0; p < np; ++p) {
    const ContactHistory& h = old_list.history[p];
    if (h.overlap_prev <= 0) continue;
    std::uint32_t a = old_to_new[old_list.first[p]], b = old_to_new[old_list.second[p]];
    const bool flipped = a > b;
    if (flipped) std::swap(a, b);
    for (std::uint32_t q = fresh.row_start[a]; q < fresh.row_start[a + 1]; ++q) {
      if (fresh.second[q] != b) continue;
      fresh.history[q] = h;
      if (flipped) {
        fresh.history[q].spring = -1.0 * h.spring;
        fresh.history[q].force_prev = -1.0 * h.force_prev;
      }
      break;
    }
  }
}

}  // namespace frazil
