// The slab-ordered contact lists the engine steps on (contact_list.hpp): slab grid and
// layout, the sort, the build, and the history carried across rebuilds and checkpoints.
#include "frazil/neighbor/contact_list.hpp"

#include <immintrin.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <vector>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "cell_walk.hpp"

namespace frazil {

std::int64_t slab_key(const CellGrid& grid, double x, double y, double z) { return cells::point_key(grid, x, y, z); }

namespace {

// Room for n entries. Growing frees the old block before taking the new one, with a
// quarter to spare: no copy of contents about to be overwritten, no old and new block
// alive at once, and no string of ever larger holes left in the heap by lists that grow
// a little at every rebuild while a bed forms (they all count in the resident set).
template <class T>
void make_room(std::vector<T>& v, std::size_t n) {
  if (n <= v.capacity()) return;
  std::vector<T>().swap(v);
  v.reserve(n + n / 4 + 64);
}

// A list that must grow to n contacts first lets go of all its per-contact arrays and
// hands their pages back, then takes the larger blocks (from the top of the heap).
// Otherwise the old blocks stay resident as holes for the rest of the build: the whole
// paper case's peak rose and fell by 70 B per particle with where they fell (954-1,027
// over four runs of the same lists), and came to 872-878 B with this.
void release_if_short(ContactList& list, std::size_t n) {
  if (n <= list.partner.capacity()) return;
  std::vector<std::uint32_t>().swap(list.partner);
  std::vector<std::uint32_t>().swap(list.owner);
  HistoryArrays& h = list.history;
  for (auto* a : {&h.damping, &h.overlap, &h.fx, &h.fy, &h.fz, &h.sx, &h.sy, &h.sz}) std::vector<double>().swap(*a);
#if defined(__GLIBC__)
  malloc_trim(0);
#endif
}

// A particle's search: the index ranges of the cells it covers (build_contact_list).
struct Stencil {
  std::int64_t key = -1;
  int count = 0, own = -1;
  std::uint32_t begin[27], end[27];
};

struct SearchInputs {
  const double *x, *y, *z, *radius;
  std::size_t n;
  bool periodic;
  double lx, ly, hx, hy, skin;
};

// Candidate j of particle i: emitted if within reach, marked if in touch.
template <class Emit>
[[gnu::always_inline]] inline void search_one(const SearchInputs& in, std::size_t i, std::uint32_t j, Emit&& emit) {
  double dx = in.x[j] - in.x[i], dy = in.y[j] - in.y[i];
  const double dz = in.z[j] - in.z[i];
  if (in.periodic) {
    if (dx > in.hx) dx -= in.lx; else if (dx < -in.hx) dx += in.lx;
    if (dy > in.hy) dy -= in.ly; else if (dy < -in.hy) dy += in.ly;
  }
  const double reach = (in.radius[i] + in.skin) + in.radius[j], r2 = dx * dx + dy * dy + dz * dz;
  if (r2 < reach * reach) {
    const double touch = in.radius[i] + in.radius[j];
    emit(j, r2 < touch * touch);
  }
}

// Particle i's candidates, range by range, four at a time (consecutive particles, so
// plain loads; a lane past the range's end masked off), the last few of the array by
// search_one: the same operations per lane as search_one, so the same pairs, emitted in
// the same (ascending) order, with no branch per candidate (the scalar test
// mispredicted at most hits). AVX2 registers: on baseline x86-64 the same code spilled,
// slower than the scalar loop.
template <class Emit>
[[gnu::target("avx2")]] void search_avx2(const SearchInputs& in, std::size_t i, const Stencil& st, Emit&& emit) {
  typedef double V4 __attribute__((vector_size(32)));
  typedef long long M4 __attribute__((vector_size(32)));
  auto load4 = [](const double* p) {
    V4 v;
    std::memcpy(&v, p, sizeof v);
    return v;
  };
  const double xi = in.x[i], yi = in.y[i], zi = in.z[i], ri = in.radius[i] + in.skin, rad_i = in.radius[i];
  for (int k = 0; k < st.count; ++k) {
    const std::uint32_t j0 = k == st.own ? static_cast<std::uint32_t>(i) + 1 : st.begin[k], e = st.end[k];
    std::uint32_t j = j0;
    for (; j < e && j + 4 <= in.n; j += 4) {
      V4 dx = load4(in.x + j) - xi, dy = load4(in.y + j) - yi;
      const V4 dz = load4(in.z + j) - zi;
      if (in.periodic) {
        dx = dx > in.hx ? dx - in.lx : (dx < -in.hx ? dx + in.lx : dx);
        dy = dy > in.hy ? dy - in.ly : (dy < -in.hy ? dy + in.ly : dy);
      }
      const V4 rj = load4(in.radius + j);
      const V4 reach = ri + rj, r2 = dx * dx + dy * dy + dz * dz;
      const M4 hit = r2 < reach * reach;
      unsigned bits = static_cast<unsigned>(_mm256_movemask_pd(reinterpret_cast<__m256d>(hit)));
      if (e - j < 4) bits &= (1u << (e - j)) - 1;
      if (!bits) continue;
      const V4 touch = rad_i + rj;
      const M4 t = r2 < touch * touch;
      const unsigned tb = static_cast<unsigned>(_mm256_movemask_pd(reinterpret_cast<__m256d>(t)));
      while (bits) {
        const int l = __builtin_ctz(bits);
        emit(j + static_cast<std::uint32_t>(l), ((tb >> l) & 1u) != 0);
        bits &= bits - 1;
      }
    }
    for (; j < e; ++j) search_one(in, i, j, emit);
  }
}

void fill_zero(std::vector<double>& v, std::size_t n) {
  make_room(v, n);
  v.assign(n, 0.0);
}

}  // namespace

void HistoryArrays::resize(std::size_t n, bool tangential) {
  for (auto* a : {&damping, &overlap, &fx, &fy, &fz}) fill_zero(*a, n);
  for (auto* a : {&sx, &sy, &sz}) {
    if (tangential) fill_zero(*a, n);
    else a->clear();
  }
}

std::size_t HistoryArrays::bytes() const {
  std::size_t b = 0;
  for (auto* a : {&damping, &overlap, &fx, &fy, &fz, &sx, &sy, &sz}) b += a->capacity() * sizeof(double);
  return b;
}

std::size_t ContactList::bytes() const {
  return (row.capacity() + partner.capacity() + owner.capacity() + wall_row.capacity() + wall_particle.capacity() +
          slabs.start.capacity()) * 4 +
         wall.capacity() + history.bytes() + wall_history.bytes();
}

CellGrid make_slab_grid(const Domain& domain, double cutoff, const std::vector<double>& z) {
  CellGrid g = make_grid(domain, cutoff, z);
  // Wider columns (23 of 1 cutoff become 20 of 1.15): the search looks at a little more
  // space at a rebuild, and every slab gets the same share of the particles.
  if (g.nx >= 4 && g.nx % 4 != 0) {
    g.nx -= g.nx % 4;
    g.wx = domain.size_x / g.nx;
  }
  return g;
}

SlabLayout make_slabs(const CellGrid& grid) {
  SlabLayout s;
  const int nx = grid.nx;
  // The number of slabs is a multiple of 4, so that the force sweep's chunks (at most
  // 16, at least 2 slabs each) split evenly between 2 threads. On a grid from
  // make_slab_grid every slab is one column, all equally wide; spreading 23 columns over
  // 20 slabs instead put two columns in slabs 0, 6 and 13, and the threads got 7 : 5
  // columns of work (measured: 40 % longer for one thread). The layout must not
  // depend on the thread count: it decides which particle owns a pair and so the order
  // of every sum.
  const int unit = 4;
  if (grid.periodic) {
    // Periodic: at least 4 slabs, so that a slab's two neighbours are different slabs
    // (slab n-1 is next to slab 0).
    if (nx >= 4) {
      s.count = nx - nx % unit;
      s.wraps = true;
    }
  } else if (nx >= 4) {
    s.count = nx - nx % unit;
  } else if (nx >= 2) {
    s.count = nx;
  }
  s.slab_of_column.resize(nx);
  for (int cx = 0; cx < nx; ++cx)
    s.slab_of_column[cx] = static_cast<int>(static_cast<std::int64_t>(cx) * s.count / nx);
  s.start.assign(s.count + 1, 0);
  return s;
}


void slab_sort_order(const CellGrid& grid, SlabLayout& layout, const std::vector<double>& x,
                     const std::vector<double>& y, const std::vector<double>& z,
                     std::vector<std::uint32_t>& order, std::vector<std::int64_t>& key) {
  const std::size_t n = x.size();
  key.resize(n);
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) key[i] = slab_key(grid, x[i], y[i], z[i]);
  std::vector<std::uint32_t> start;
  counting_sort(key, grid.count(), start, &order);
  // Slab boundaries: a column's cells are keys [cx * ny * nz, (cx + 1) * ny * nz).
  const std::int64_t per_column = std::int64_t(grid.ny) * grid.nz;
  layout.start.assign(layout.count + 1, static_cast<std::uint32_t>(n));
  for (int cx = grid.nx - 1; cx >= 0; --cx)
    layout.start[layout.slab_of_column[cx]] = start[cx * per_column];
  layout.start[0] = 0;
}

void build_contact_list(const CellGrid& grid, const SlabLayout& layout, const Domain& domain, double skin,
                        const std::vector<double>& x, const std::vector<double>& y,
                        const std::vector<double>& z, const std::vector<double>& radius,
                        bool tangential, ContactList& out, std::vector<std::uint32_t>* scratch) {
  const std::size_t n = x.size();
  out.slabs = layout;
  // Particles are in key order already: each cell's members are one index range.
  std::vector<std::int64_t> cell(n);
  std::vector<std::uint32_t> cell_start;
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) cell[i] = slab_key(grid, x[i], y[i], z[i]);
  counting_sort(cell, grid.count(), cell_start, nullptr);
  const bool periodic = domain.sides == Sides::periodic;
  const double lx = domain.size_x, ly = domain.size_y, hx = 0.5 * lx, hy = 0.5 * ly;

  // The cells a particle's search covers, worked out once per cell (its particles are
  // consecutive): neighbour_cells and cell_of_key take a dozen integer divisions, which
  // per particle were a third of a rebuild. Within its own slab a particle pairs only
  // with higher indices: the slab's cells of lower key (lower indices) are left out, its
  // own cell searched from the particle on (own), the others whole.
  auto stencil = [&](std::int64_t key, Stencil& st) {
    if (st.key == key) return;
    st.key = key;
    const cells::CellIndex ci = cells::cell_of_key(grid, key);
    const int slab = layout.slab_of_column[ci.cx], next = layout.next(slab);
    std::int64_t nb[27];
    int cols[27];
    const int count = cells::neighbour_cells(
        grid, ci,
        [&](int xx) {
          const int t = layout.slab_of_column[xx];
          return t == slab || t == next ? t : -1;  // the lower slab owns the other pairs
        },
        nb, cols);
    st.count = 0;
    st.own = -1;
    for (int k = 0; k < count; ++k) {
      const bool same = cols[k] == slab;
      if (same && nb[k] < key) continue;
      const bool own = same && nb[k] == key;
      const std::uint32_t b = cell_start[nb[k]], e = cell_start[nb[k] + 1];
      // A cell whose particles follow the previous range's (the next cell up a column)
      // extends it: the same partners in the same order, a third of the short loops
      // (and their mispredicted exits) of two particles a cell.
      if (!own && st.count > 0 && st.end[st.count - 1] == b) {
        st.end[st.count - 1] = e;
        continue;
      }
      if (own) st.own = st.count;
      st.begin[st.count] = b;
      st.end[st.count++] = e;
    }
  };
  const SearchInputs search{x.data(), y.data(), z.data(), radius.data(), n, periodic, lx, ly, hx, hy, skin};
  static const bool wide = __builtin_cpu_supports("avx2");
  auto visit = [&](std::size_t i, Stencil& st, auto&& emit) {
    stencil(cell[i], st);
    if (wide) {
      search_avx2(search, i, st, emit);
      return;
    }
    for (int k = 0; k < st.count; ++k) {
      const std::uint32_t j0 = k == st.own ? static_cast<std::uint32_t>(i) + 1 : st.begin[k];
      for (std::uint32_t j = j0; j < st.end[k]; ++j) search_one(search, i, j, emit);
    }
  };
  // One search per particle: its partners go to a fixed number of scratch slots (a
  // particle with more, rare, is searched again when the list is filled; a settled bed
  // lists 3 per particle, the impact about 4.5), the pairs in touch marked by kTouch.
  // Particle i's touching pairs are counted in row[i + 1], its near ones in row[n + i + 1].
  constexpr std::uint32_t kSlots = 8, kTouch = 0x80000000u;  // indices stay below 2^31 (kMaxParticles)
  std::vector<std::uint32_t> local;
  std::vector<std::uint32_t>& found = scratch ? *scratch : local;
  if (found.size() < n * kSlots) found.resize(n * kSlots);
  out.row.assign(2 * n + 1, 0);
#pragma omp parallel
  {
    Stencil st;
#pragma omp for schedule(dynamic, 512)
    for (std::size_t i = 0; i < n; ++i) {
      std::uint32_t count = 0, touching = 0;
      std::uint32_t* slot = found.data() + i * kSlots;
      visit(i, st, [&](std::uint32_t j, bool touch) {
        if (count < kSlots) slot[count] = touch ? j | kTouch : j;
        ++count;
        touching += touch;
      });
      out.row[i + 1] = touching;
      out.row[n + i + 1] = count - touching;
    }
  }
  for (std::size_t k = 0; k < 2 * n; ++k) out.row[k + 1] += out.row[k];
  const std::size_t np = out.row[2 * n];
  release_if_short(out, np);
  make_room(out.partner, np);
  make_room(out.owner, np);
  out.partner.resize(np);
  out.owner.resize(np);
  out.history.resize(np, tangential);
#pragma omp parallel for schedule(dynamic, 512)
  for (std::size_t i = 0; i < n; ++i) {
    std::uint32_t at_touch = out.row[i], at_near = out.row[n + i];
    const std::uint32_t count = out.row[i + 1] - at_touch + out.row[n + i + 1] - at_near;
    const auto owner = static_cast<std::uint32_t>(i);
    auto put = [&](std::uint32_t j, bool touch) {
      std::uint32_t& at = touch ? at_touch : at_near;
      out.owner[at] = owner;
      out.partner[at++] = j;
    };
    if (count <= kSlots) {
      const std::uint32_t* slot = found.data() + i * kSlots;
      for (std::uint32_t k = 0; k < count; ++k) put(slot[k] & ~kTouch, (slot[k] & kTouch) != 0);
    } else {
      Stencil st;
      visit(i, st, put);
    }
  }
  // Walls.
  out.wall_row.assign(n + 1, 0);
  out.wall.clear();
  out.wall_particle.clear();
  const bool sides = domain.sides == Sides::walls;
  for (std::size_t i = 0; i < n; ++i) {
    const double reach = radius[i] + skin;
    if (domain.ground && z[i] < reach) out.wall.push_back(Wall::ground);
    if (sides) {
      if (x[i] < reach) out.wall.push_back(Wall::x_low);
      if (domain.size_x - x[i] < reach) out.wall.push_back(Wall::x_high);
      if (y[i] < reach) out.wall.push_back(Wall::y_low);
      if (domain.size_y - y[i] < reach) out.wall.push_back(Wall::y_high);
    }
    out.wall_particle.resize(out.wall.size(), static_cast<std::uint32_t>(i));
    out.wall_row[i + 1] = static_cast<std::uint32_t>(out.wall.size());
  }
  out.wall_history.resize(out.wall.size(), tangential);
}

namespace {

// The contact of a and b in `list`: its index, and whether b owns it (orientation flipped).
inline bool find_contact(const ContactList& list, std::uint32_t a, std::uint32_t b, std::uint32_t& at, bool& flipped) {
  const std::size_t n = list.particles();
  for (const std::uint32_t part : {std::uint32_t{0}, static_cast<std::uint32_t>(n)}) {
    for (std::uint32_t q = list.row[part + a]; q < list.row[part + a + 1]; ++q)
      if (list.partner[q] == b) {
        at = q;
        flipped = false;
        return true;
      }
    for (std::uint32_t q = list.row[part + b]; q < list.row[part + b + 1]; ++q)
      if (list.partner[q] == a) {
        at = q;
        flipped = true;
        return true;
      }
  }
  return false;
}

inline ContactHistory flip(ContactHistory h) {
  h.spring = -1.0 * h.spring;
  h.force_prev = -1.0 * h.force_prev;
  return h;
}

inline void carry_wall(const ContactList& fresh_const, ContactList& fresh, std::uint32_t a, Wall wall,
                       const ContactHistory& h) {
  for (std::uint32_t q = fresh_const.wall_row[a]; q < fresh_const.wall_row[a + 1]; ++q)
    if (fresh_const.wall[q] == wall) {
      fresh.wall_history.set(q, h);
      return;
    }
}

}  // namespace

void transfer_history(const ContactList& old_list, const std::vector<std::uint32_t>& old_to_new,
                      ContactList& fresh) {
  const std::size_t n = old_list.particles();
#pragma omp parallel for schedule(static)
  for (std::size_t i = 0; i < n; ++i) {
    old_list.for_each_owned(static_cast<std::uint32_t>(i), [&](std::uint32_t p) {
      if (!(old_list.history.overlap[p] > 0)) return;
      std::uint32_t at;
      bool flipped;
      if (!find_contact(fresh, old_to_new[i], old_to_new[old_list.partner[p]], at, flipped)) return;
      const ContactHistory h = old_list.history.get(p);
      fresh.history.set(at, flipped ? flip(h) : h);
    });
    for (std::uint32_t p = old_list.wall_row[i]; p < old_list.wall_row[i + 1]; ++p)
      if (old_list.wall_history.overlap[p] > 0)
        carry_wall(fresh, fresh, old_to_new[i], old_list.wall[p], old_list.wall_history.get(p));
  }
}

void transfer_history(const PairList& pairs, const WallList& walls, ContactList& fresh) {
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const ContactHistory& h = pairs.history[p];
    if (!(h.overlap_prev > 0)) continue;
    std::uint32_t at;
    bool flipped;
    if (find_contact(fresh, pairs.first[p], pairs.second[p], at, flipped)) fresh.history.set(at, flipped ? flip(h) : h);
  }
  for (std::size_t p = 0; p < walls.size(); ++p)
    if (walls.history[p].overlap_prev > 0) carry_wall(fresh, fresh, walls.particle[p], static_cast<Wall>(walls.wall[p]), walls.history[p]);
}

PairList to_pair_list(const ContactList& list) {
  PairList out;
  out.first.reserve(list.size());
  out.second.reserve(list.size());
  out.history.reserve(list.size());
  for (std::size_t p = 0; p < list.size(); ++p) {
    const std::uint32_t a = list.owner[p], b = list.partner[p];
    const ContactHistory h = list.history.get(p);
    out.first.push_back(std::min(a, b));
    out.second.push_back(std::max(a, b));
    out.history.push_back(a < b ? h : flip(h));
  }
  return out;
}

WallList to_wall_list(const ContactList& list) {
  WallList out;
  const std::size_t n = list.wall_row.empty() ? 0 : list.wall_row.size() - 1;
  out.row_start = list.wall_row;
  for (std::size_t i = 0; i < n; ++i)
    for (std::uint32_t p = list.wall_row[i]; p < list.wall_row[i + 1]; ++p) {
      out.particle.push_back(static_cast<std::uint32_t>(i));
      out.wall.push_back(static_cast<std::uint8_t>(list.wall[p]));
      out.history.push_back(list.wall_history.get(p));
    }
  return out;
}

}  // namespace frazil
