// Neighbour search against brute force, and contact history across rebuilds.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <random>
#include <set>

#include "frazil/neighbor/contact_list.hpp"
#include "frazil/neighbor/pair_list.hpp"
#include "frazil/simulation.hpp"

using namespace frazil;

namespace {

struct Cloud {
  std::vector<double> x, y, z, r;
};

Cloud random_cloud(std::size_t n, double lx, double ly, double lz, double r_lo, double r_hi, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  Cloud c;
  for (std::size_t i = 0; i < n; ++i) {
    c.x.push_back(lx * u(rng));
    c.y.push_back(ly * u(rng));
    c.z.push_back(lz * u(rng));
    c.r.push_back(r_lo + (r_hi - r_lo) * u(rng));
  }
  return c;
}

std::set<std::pair<std::uint32_t, std::uint32_t>> brute_force(const Cloud& c, const Domain& d, double skin) {
  std::set<std::pair<std::uint32_t, std::uint32_t>> out;
  const bool periodic = d.sides == Sides::periodic;
  for (std::size_t i = 0; i < c.x.size(); ++i) {
    for (std::size_t j = i + 1; j < c.x.size(); ++j) {
      double dx = c.x[j] - c.x[i], dy = c.y[j] - c.y[i];
      const double dz = c.z[j] - c.z[i];
      if (periodic) {
        dx -= d.size_x * std::round(dx / d.size_x);
        dy -= d.size_y * std::round(dy / d.size_y);
      }
      const double reach = c.r[i] + c.r[j] + skin;
      if (dx * dx + dy * dy + dz * dz < reach * reach) out.insert({i, j});
    }
  }
  return out;
}

}  // namespace

TEST(PairList, FindsExactlyTheBruteForceSet) {
  for (Sides sides : {Sides::periodic, Sides::walls}) {
    for (unsigned seed : {1u, 2u, 3u}) {
      for (double lx : {0.2, 0.13}) {  // 0.13: only two cells across, neighbours wrap onto each other
        Domain d;
        d.size_x = lx;
        d.size_y = 0.17;
        d.sides = sides;
        const Cloud c = random_cloud(1500, d.size_x, d.size_y, 0.3, 0.005, 0.015, seed);
        const double skin = 0.003;
        const CellGrid grid = make_grid(d, 2 * 0.015 + skin, c.z);
        const PairList list = build_pairs(grid, d, skin, c.x, c.y, c.z, c.r);
        std::set<std::pair<std::uint32_t, std::uint32_t>> found;
        for (std::size_t p = 0; p < list.size(); ++p) {
          EXPECT_LT(list.first[p], list.second[p]);
          EXPECT_TRUE(found.insert({list.first[p], list.second[p]}).second) << "duplicate pair";
        }
        EXPECT_EQ(found, brute_force(c, d, skin)) << "seed " << seed << " lx " << lx;
        // CSR consistency.
        for (std::size_t i = 0; i + 1 < list.row_start.size(); ++i)
          for (std::uint32_t p = list.row_start[i]; p < list.row_start[i + 1]; ++p) EXPECT_EQ(list.first[p], i);
      }
    }
  }
}

// The slab-ordered lists the engine steps with: the brute-force set, each pair once,
// owned within its slab or by the slab before; a slab count that is a multiple of 4 with
// every slab one equally wide column (23 cutoffs across: 20 columns), so that two threads
// get the same share of each phase.
TEST(ContactList, SlabListsFindTheBruteForceSetInEquallyWideSlabs) {
  for (Sides sides : {Sides::periodic, Sides::walls}) {
    Domain d;
    d.sides = sides;
    const double r_hi = 0.0105, skin = 0.001, cutoff = 2 * r_hi + skin;
    d.size_x = 23.5 * cutoff;
    d.size_y = 6.2 * cutoff;
    Cloud c = random_cloud(3000, d.size_x, d.size_y, 0.12, 0.006, r_hi, 11);
    const CellGrid grid = make_slab_grid(d, cutoff, c.z);
    ASSERT_EQ(grid.nx, 20);
    EXPECT_GE(grid.wx, cutoff);
    SlabLayout layout = make_slabs(grid);
    ASSERT_EQ(layout.count, 20);
    EXPECT_EQ(layout.wraps, sides == Sides::periodic);
    for (int cx = 0; cx < grid.nx; ++cx) EXPECT_EQ(layout.slab_of_column[cx], cx);
    std::vector<std::uint32_t> order;
    std::vector<std::int64_t> keys;
    slab_sort_order(grid, layout, c.x, c.y, c.z, order, keys);
    Cloud sorted;
    for (const std::uint32_t k : order) {
      sorted.x.push_back(c.x[k]); sorted.y.push_back(c.y[k]); sorted.z.push_back(c.z[k]); sorted.r.push_back(c.r[k]);
    }
    ContactList list;
    build_contact_list(grid, layout, d, skin, sorted.x, sorted.y, sorted.z, sorted.r, true, list);
    std::vector<int> slab_of(sorted.x.size());
    for (int s = 0; s < layout.count; ++s) {
      // Equal widths: each slab holds its share of a uniform cloud (3000 / 20 = 150).
      EXPECT_NEAR(layout.start[s + 1] - layout.start[s], 150.0, 60.0) << "slab " << s;
      for (std::uint32_t i = layout.start[s]; i < layout.start[s + 1]; ++i) {
        slab_of[i] = s;
        EXPECT_GE(sorted.x[i], s * grid.wx);
        EXPECT_LE(sorted.x[i], (s + 1) * grid.wx);
      }
    }
    std::set<std::pair<std::uint32_t, std::uint32_t>> found;
    for (std::uint32_t i = 0; i < list.particles(); ++i)
      list.for_each_owned(i, [&](std::uint32_t p) {
        const std::uint32_t j = list.partner[p];
        EXPECT_TRUE(slab_of[j] == slab_of[i] || slab_of[j] == layout.next(slab_of[i])) << i << " " << j;
        EXPECT_TRUE(found.insert({std::min<std::uint32_t>(i, j), std::max<std::uint32_t>(i, j)}).second) << "duplicate";
        EXPECT_EQ(list.owner[p], i);
        // The touching part holds exactly the pairs in touch at the list positions.
        double dx = sorted.x[j] - sorted.x[i], dy = sorted.y[j] - sorted.y[i];
        const double dz = sorted.z[j] - sorted.z[i];
        if (sides == Sides::periodic) {
          dx -= d.size_x * std::round(dx / d.size_x);
          dy -= d.size_y * std::round(dy / d.size_y);
        }
        const double reach = sorted.r[i] + sorted.r[j];
        EXPECT_EQ(p < list.row[list.particles()], dx * dx + dy * dy + dz * dz < reach * reach) << i << " " << j;
      });
    EXPECT_EQ(found, brute_force(sorted, d, skin));
    EXPECT_GT(list.row[list.particles()], 0u);  // both parts are there
    EXPECT_LT(list.row[list.particles()], list.size());
  }
}

TEST(PairList, HistoryFollowsPermutationAndFlipsWithOrientation) {
  Domain d;
  d.size_x = d.size_y = 0.2;
  const Cloud c = random_cloud(400, 0.2, 0.2, 0.2, 0.01, 0.012, 7);
  const CellGrid grid = make_grid(d, 0.03, c.z);
  PairList old_list = build_pairs(grid, d, 0.005, c.x, c.y, c.z, c.r);
  ASSERT_GT(old_list.size(), 10u);
  for (std::size_t p = 0; p < old_list.size(); ++p) {
    old_list.history[p].overlap_prev = 1e-6 * (p + 1);
    old_list.history[p].spring = {double(p), 2.0 * p, -1.0 * p};
  }
  // Reverse the particle order: every pair's orientation flips.
  const std::size_t n = c.x.size();
  Cloud rev;
  std::vector<std::uint32_t> old_to_new(n);
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t i = n - 1 - k;
    rev.x.push_back(c.x[i]); rev.y.push_back(c.y[i]); rev.z.push_back(c.z[i]); rev.r.push_back(c.r[i]);
    old_to_new[i] = static_cast<std::uint32_t>(k);
  }
  PairList fresh = build_pairs(grid, d, 0.005, rev.x, rev.y, rev.z, rev.r);
  ASSERT_EQ(fresh.size(), old_list.size());
  transfer_history(old_list, old_to_new, fresh);
  for (std::size_t p = 0; p < old_list.size(); ++p) {
    const std::uint32_t a = old_to_new[old_list.second[p]], b = old_to_new[old_list.first[p]];
    bool matched = false;
    for (std::uint32_t q = fresh.row_start[a]; q < fresh.row_start[a + 1]; ++q) {
      if (fresh.second[q] != b) continue;
      matched = true;
      EXPECT_EQ(fresh.history[q].overlap_prev, old_list.history[p].overlap_prev);
      EXPECT_EQ(fresh.history[q].spring.x, -old_list.history[p].spring.x);
      EXPECT_EQ(fresh.history[q].spring.y, -old_list.history[p].spring.y);
    }
    EXPECT_TRUE(matched);
  }
}

// Many frictional contacts, periodic sides: rebuilding (sorting, wrapping, new lists) every
// step must give the same motion as the normal skin-triggered rebuilds, to round-off.
TEST(PairList, HistorySurvivesRebuildsInADenseFrictionalPacking) {
  omp_set_num_threads(2);
  SimConfig c;
  c.particle_material.youngs_modulus = 1e7;  // soft: many long-lived contacts, large dt
  c.wall_material = c.particle_material;
  c.particle_restitution = RestitutionModel::parse({{"model", "constant"}, {"e", 0.3}});
  c.wall_restitution = c.particle_restitution;
  c.dt = 2e-5;
  c.domain.size_x = c.domain.size_y = 0.12;
  ParticleInit init;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-0.002, 0.002);
  for (int iz = 0; iz < 6; ++iz)
    for (int iy = 0; iy < 4; ++iy)
      for (int ix = 0; ix < 4; ++ix) {
        init.x.push_back(0.015 + 0.03 * ix + u(rng));
        init.y.push_back(0.015 + 0.03 * iy + u(rng));
        init.z.push_back(0.02 + 0.031 * iz);
        init.vx.push_back(0.3 * u(rng) / 0.002);
        init.vy.push_back(0.3 * u(rng) / 0.002);
        init.vz.push_back(0);
        init.radius.push_back(0.014);
      }
  Simulation a(c, init), b(c, init);
  for (int k = 0; k < 4000; ++k) {
    a.step();
    b.step();
    b.rebuild();
  }
  EXPECT_GT(a.diagnostics().get("contacts"), 40);
  const std::vector<double> xa = a.by_id(a.state().x), xb = b.by_id(b.state().x);
  const std::vector<double> wa = a.by_id(a.state().wz), wb = b.by_id(b.state().wz);
  for (std::size_t i = 0; i < xa.size(); ++i) {
    double dx = xa[i] - xb[i];
    dx -= c.domain.size_x * std::round(dx / c.domain.size_x);
    EXPECT_NEAR(dx, 0.0, 1e-9);
    EXPECT_NEAR(wa[i], wb[i], 1e-6 * (1 + std::fabs(wa[i])));
  }
}
