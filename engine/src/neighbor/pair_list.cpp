#include "frazil/neighbor/pair_list.hpp"

#include <algorithm>
#include <cmath>
#include <omp.h>

namespace frazil {

std::int64_t CellGrid::cell_of(double x, double y, double z) const {
  auto index = [](double v, double v0, double w, int n, bool wrap) {
    long k = static_cast<long>(std::floor((v - v0) / w));
    if (wrap) {
      k %= n;
      if (k < 0) k += n;
    } else {
      k = std::clamp<long>(k, 0, n - 1);
    }
    return k;
  };
  const long cx = index(x, x0, wx, nx, periodic), cy = index(y, y0, wy, ny, periodic);
  const long cz = index(z, z0, wz, nz, false);
  return (std::int64_t(cz) * ny + cy) * nx + cx;
}

CellGrid make_grid(const Domain& domain, double cutoff, const std::vector<double>& z) {
  CellGrid g;
  g.periodic = domain.sides == Sides::periodic;
  g.nx = std::max(1, static_cast<int>(std::floor(domain.size_x / cutoff)));
  g.ny = std::max(1, static_cast<int>(std::floor(domain.size_y / cutoff)));
  g.wx = domain.size_x / g.nx;
  g.wy = domain.size_y / g.ny;
  double zmin = 0, zmax = 0;
  if (!z.empty()) {
    const auto [lo, hi] = std::minmax_element(z.begin(), z.end());
    zmin = *lo;
    zmax = *hi;
  }
  g.z0 = zmin;
  g.wz = cutoff;
  g.nz = static_cast<int>(std::floor((zmax - zmin) / cutoff)) + 1;
  return g;
}

std::vector<std::uint32_t> cell_sort_order(const CellGrid& grid, const std::vector<double>& x,
                                           const std::vector<double>& y, const std::vector<double>& z) {
  const std::size_t n = x.size();
  std::vector<std::int64_t> cell(n);
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) cell[i] = grid.cell_of(x[i], y[i], z[i]);
  std::vector<std::uint32_t> start(grid.count() + 1, 0);
  for (std::size_t i = 0; i < n; ++i) ++start[cell[i] + 1];
  for (std::int64_t c = 0; c < grid.count(); ++c) start[c + 1] += start[c];
  std::vector<std::uint32_t> order(n);
  for (std::size_t i = 0; i < n; ++i) order[start[cell[i]]++] = static_cast<std::uint32_t>(i);
  return order;
}

namespace {

// The distinct neighbour cells of a cell (itself included), wrapped where periodic.
int neighbour_cells(const CellGrid& g, int cx, int cy, int cz, std::int64_t out[27]) {
  int count = 0;
  for (int dz = -1; dz <= 1; ++dz) {
    const int z = cz + dz;
    if (z < 0 || z >= g.nz) continue;
    for (int dy = -1; dy <= 1; ++dy) {
      int y = cy + dy;
      if (g.periodic) y = (y + g.ny) % g.ny;
      else if (y < 0 || y >= g.ny) continue;
      for (int dx = -1; dx <= 1; ++dx) {
        int x = cx + dx;
        if (g.periodic) x = (x + g.nx) % g.nx;
        else if (x < 0 || x >= g.nx) continue;
        const std::int64_t c = (std::int64_t(z) * g.ny + y) * g.nx + x;
        if (std::find(out, out + count, c) == out + count) out[count++] = c;
      }
    }
  }
  return count;
}

}  // namespace

PairList build_pairs(const CellGrid& grid, const Domain& domain, double skin,
                     const std::vector<double>& x, const std::vector<double>& y,
                     const std::vector<double>& z, const std::vector<double>& radius) {
  const std::size_t n = x.size();
  // Bucket particles by cell (a counting sort of indices; stable).
  std::vector<std::int64_t> cell(n);
  for (std::size_t i = 0; i < n; ++i) cell[i] = grid.cell_of(x[i], y[i], z[i]);
  std::vector<std::uint32_t> cell_start(grid.count() + 1, 0), members(n);
  for (std::size_t i = 0; i < n; ++i) ++cell_start[cell[i] + 1];
  for (std::int64_t c = 0; c < grid.count(); ++c) cell_start[c + 1] += cell_start[c];
  {
    std::vector<std::uint32_t> fill(cell_start.begin(), cell_start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) members[fill[cell[i]]++] = static_cast<std::uint32_t>(i);
  }
  const bool periodic = domain.sides == Sides::periodic;
  const double lx = domain.size_x, ly = domain.size_y, hx = 0.5 * lx, hy = 0.5 * ly;

  // Two passes over particles (count, then fill) so each row is built by one thread in
  // a fixed order: the list is the same for any number of threads.
  auto visit = [&](std::size_t i, auto&& emit) {
    const std::int64_t c = cell[i];
    const int cx = static_cast<int>(c % grid.nx), cy = static_cast<int>((c / grid.nx) % grid.ny),
              cz = static_cast<int>(c / (std::int64_t(grid.nx) * grid.ny));
    std::int64_t nb[27];
    const int count = neighbour_cells(grid, cx, cy, cz, nb);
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
  // Transposed index, stable in pair order.
  list.col_start.assign(n + 1, 0);
  for (std::size_t p = 0; p < np; ++p) ++list.col_start[list.second[p] + 1];
  for (std::size_t i = 0; i < n; ++i) list.col_start[i + 1] += list.col_start[i];
  list.col_pair.resize(np);
  std::vector<std::uint32_t> fill(list.col_start.begin(), list.col_start.end() - 1);
  for (std::size_t p = 0; p < np; ++p) list.col_pair[fill[list.second[p]]++] = static_cast<std::uint32_t>(p);
  return list;
}

WallList build_walls(const Domain& domain, double skin, const std::vector<double>& x,
                     const std::vector<double>& y, const std::vector<double>& z,
                     const std::vector<double>& radius) {
  const std::size_t n = x.size();
  WallList list;
  list.row_start.assign(n + 1, 0);
  const bool sides = domain.sides == Sides::walls;
  for (std::size_t i = 0; i < n; ++i) {
    const double reach = radius[i] + skin;
    auto add = [&](std::uint8_t w) {
      list.particle.push_back(static_cast<std::uint32_t>(i));
      list.wall.push_back(w);
    };
    if (domain.ground && z[i] < reach) add(0);
    if (sides) {
      if (x[i] < reach) add(1);
      if (domain.size_x - x[i] < reach) add(2);
      if (y[i] < reach) add(3);
      if (domain.size_y - y[i] < reach) add(4);
    }
    list.row_start[i + 1] = static_cast<std::uint32_t>(list.particle.size());
  }
  list.history.assign(list.particle.size(), ContactHistory{});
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

void transfer_history(const WallList& old_list, const std::vector<std::uint32_t>& old_to_new,
                      WallList& fresh) {
  const std::size_t nw = old_list.size();
#pragma omp parallel for schedule(static)
  for (std::size_t p = 0; p < nw; ++p) {
    const ContactHistory& h = old_list.history[p];
    if (h.overlap_prev <= 0) continue;
    const std::uint32_t a = old_to_new[old_list.particle[p]];
    for (std::uint32_t q = fresh.row_start[a]; q < fresh.row_start[a + 1]; ++q) {
      if (fresh.wall[q] == old_list.wall[p]) {
        fresh.history[q] = h;
        break;
      }
    }
  }
}

}  // namespace frazil
