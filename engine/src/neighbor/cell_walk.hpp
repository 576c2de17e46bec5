#pragma once
// The cell arithmetic both list builders share: the reference build_pairs (pair_list.cpp)
// and the slab-ordered lists (contact_list.cpp). Inline, as each runs per particle of a
// rebuild.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "frazil/neighbor/pair_list.hpp"

namespace frazil::cells {

// The cell of a point: x and y wrapped where periodic, z (and unwrapped x, y) clamped.
struct CellIndex {
  int cx, cy, cz;
};

inline CellIndex cell_index(const CellGrid& g, double x, double y, double z) {
  auto index = [](double v, double v0, double w, int n, bool wrap) {
    long k = static_cast<long>(std::floor((v - v0) / w));
    if (wrap) {
      k %= n;
      if (k < 0) k += n;
    } else {
      k = std::clamp<long>(k, 0, n - 1);
    }
    return static_cast<int>(k);
  };
  return {index(x, g.x0, g.wx, g.nx, g.periodic), index(y, g.y0, g.wy, g.ny, g.periodic),
          index(z, g.z0, g.wz, g.nz, false)};
}

// The cell's key: whole columns (x) together, then y, then z.
inline std::int64_t key_of(const CellGrid& g, const CellIndex& c) {
  return (std::int64_t(c.cx) * g.ny + c.cy) * g.nz + c.cz;
}

inline CellIndex cell_of_key(const CellGrid& g, std::int64_t key) {
  const std::int64_t per_column = std::int64_t(g.ny) * g.nz;
  return {static_cast<int>(key / per_column), static_cast<int>((key / g.nz) % g.ny), static_cast<int>(key % g.nz)};
}

// The one neighbour walk: the cells next to c (itself included) in key order, wrapped
// where periodic, each once. column(xx) gives a column's tag (its slab) or -1 to leave
// the column out; tag[k] is cell nb[k]'s. With fewer than 3 periodic columns or rows a
// cell can be reached from two sides; only then are repeats searched for.
template <class Column>
inline int neighbour_cells(const CellGrid& g, CellIndex c, Column&& column, std::int64_t nb[27], int tag[27]) {
  const bool wraps_onto_itself = g.periodic && (g.nx < 3 || g.ny < 3);
  int count = 0;
  for (int ddx = -1; ddx <= 1; ++ddx) {
    // The wrap by a comparison, not a modulo: xx is within one of the grid, and the
    // integer divisions (12 per cell) were most of what a list build spends outside the
    // distance tests.
    int xx = c.cx + ddx;
    if (g.periodic) xx = xx < 0 ? xx + g.nx : (xx >= g.nx ? xx - g.nx : xx);
    else if (xx < 0 || xx >= g.nx) continue;
    const int t = column(xx);
    if (t < 0) continue;
    for (int ddy = -1; ddy <= 1; ++ddy) {
      int yy = c.cy + ddy;
      if (g.periodic) yy = yy < 0 ? yy + g.ny : (yy >= g.ny ? yy - g.ny : yy);
      else if (yy < 0 || yy >= g.ny) continue;
      for (int ddz = -1; ddz <= 1; ++ddz) {
        const int zz = c.cz + ddz;
        if (zz < 0 || zz >= g.nz) continue;
        const std::int64_t k = key_of(g, {xx, yy, zz});
        if (!wraps_onto_itself || std::find(nb, nb + count, k) == nb + count) {
          tag[count] = t;
          nb[count++] = k;
        }
      }
    }
  }
  return count;
}

// The key of a point's cell (slab_key, contact_list.hpp).
inline std::int64_t point_key(const CellGrid& g, double x, double y, double z) {
  return key_of(g, cell_index(g, x, y, z));
}

}  // namespace frazil::cells
