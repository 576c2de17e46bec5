// physics.md section 8, checks 6-8, on small settling runs through the job front end.
#include <gtest/gtest.h>
#include <omp.h>

#include <set>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "figure.hpp"
#include "frazil/insertion.hpp"
#include "frazil/job.hpp"
#include "frazil/simulation.hpp"

using namespace frazil;

namespace {

JobConfig small_job(nlohmann::json extra) {
  nlohmann::json doc = {{"insertion", {{"grid", {6, 6, 5}}}}, {"time", {{"duration", 0.3}}}};
  doc.merge_patch(extra);
  return parse_job(doc);
}

bool same_bits(const std::vector<double>& a, const std::vector<double>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(double)) == 0;
}

// A low cloud (8 x 8 x 6, polydisperse), so that a 0.1 s run is mostly spent in contact.
JobConfig low_cloud(nlohmann::json extra = nlohmann::json::object()) {
  nlohmann::json doc = {{"insertion", {{"grid", {8, 8, 6}}, {"radius_max", 0.018}, {"base_height", 0.02}}},
                        {"time", {{"duration", 0.1}}}};
  doc.merge_patch(extra);
  return small_job(doc);
}

// The job's first `steps` steps on `threads` threads.
Simulation run_on(const JobConfig& job, const ParticleInit& init, int threads, std::int64_t steps) {
  omp_set_num_threads(threads);
  Simulation sim(job.sim, init);
  sim.run(steps);
  return sim;
}

// Positions, velocities, spins and the ledger's partial sums bitwise equal.
void expect_same_state(const Simulation& a, const Simulation& b, const std::string& what) {
  EXPECT_TRUE(same_bits(a.state().x, b.state().x)) << what;
  EXPECT_TRUE(same_bits(a.state().vz, b.state().vz)) << what;
  EXPECT_TRUE(same_bits(a.state().wx, b.state().wx)) << what;
  EXPECT_TRUE(same_bits(a.state().diss_slip, b.state().diss_slip)) << what;
}

}  // namespace

// Check 7: the energy ledger closes to 1e-4 of the initial energy in a frictional settling
// run of the seed's ice (Tsuji damping, force cut, Mindlin friction).
TEST(Settling, EnergyLedgerCloses) {
  omp_set_num_threads(2);
  const JobConfig job = small_job({{"time", {{"duration", 0.35}}}, {"domain", {{"sides", "walls"}}}});
  Simulation sim(job.sim, insert_particles(job));
  double worst = 0;
  while (sim.time() < job.duration) {
    sim.run(500);
    worst = std::max(worst, std::fabs(sim.diagnostics().get("energy_residual_relative")));
  }
  const Diagnostics d = sim.diagnostics();
  // The run must really dissipate: most of the energy has gone through the ledger.
  const double dissipated = d.get("dissipated_normal_damping") + d.get("dissipated_friction_slip") +
                            d.get("dissipated_tangential_stiffness") + d.get("dissipated_tangential_damping");
  EXPECT_GT(dissipated, 0.05 * sim.initial_energy());
  EXPECT_GT(d.get("dissipated_friction_slip"), 0);
  EXPECT_LT(worst, 1e-4);
  test::figure("check7.settle_ledger_residual_max", worst);
  test::figure("check7.settle_dissipated_over_initial", dissipated / sim.initial_energy());
}

// Check 6: a static bed's total ground force equals its weight within 1e-3.
TEST(Settling, StaticBedGroundForceEqualsWeight) {
  omp_set_num_threads(2);
  // Soft particles settle in fewer steps; the force balance does not depend on stiffness.
  const JobConfig job = small_job({{"material", {{"youngs_modulus", 2e7}, {"friction", 0.5}}},
                                   {"restitution", {{"model", "constant"}, {"e", 0.2}}},
                                   {"insertion", {{"base_height", 0.02}, {"velocity", 0.0}}},
                                   {"time", {{"dt", 5e-5}}}});
  Simulation sim(job.sim, insert_particles(job));
  sim.run(static_cast<std::int64_t>(1.5 / job.sim.dt));
  const Diagnostics d = sim.diagnostics();
  // Settled: the kinetic energy left is below 1e-5 of what lifting the bed by one radius
  // costs, so inertial forces are far below the 1e-3 force balance being checked.
  EXPECT_LT(d.get("kinetic_energy"), 1e-5 * d.get("weight") * 0.015);
  EXPECT_NEAR(d.get("ground_force") / d.get("weight"), 1.0, 1e-3);
  test::figure("check6.ground_force_over_weight_minus_1", d.get("ground_force") / d.get("weight") - 1);
  EXPECT_GT(d.get("coordination_number"), 3.0);
}

// Check 8 (threads): the same job with 1 and 2 threads gives the same bits.
TEST(Settling, OneAndTwoThreadsAreBitwiseEqual) {
  const JobConfig job = low_cloud();
  const ParticleInit init = insert_particles(job);
  const Simulation one = run_on(job, init, 1, 20000);
  const Simulation two = run_on(job, init, 2, 20000);
  EXPECT_GT(one.rebuilds(), 5);
  EXPECT_GT(one.diagnostics().get("contacts"), 10);
  expect_same_state(one, two, "1 and 2 threads");
  // Impact statistics: per-thread tallies summed, the same counts.
  EXPECT_GT(one.impacts().total(ImpactKind::pair), 10u);
  EXPECT_TRUE(one.impacts() == two.impacts());
  const auto da = one.diagnostics().values, db = two.diagnostics().values;
  for (std::size_t k = 0; k < da.size(); ++k)
    EXPECT_EQ(std::memcmp(&da[k].second, &db[k].second, sizeof(double)), 0) << da[k].first;
}

// The force pass runs as a wavefront over runs of slabs, threads waiting only where their
// runs meet: with 3 threads (some with one even task or none) and walled or periodic
// sides, still the bits of 1 thread.
TEST(Settling, ThreeThreadsGiveTheBitsOfOne) {
  for (const char* sides : {"periodic", "walls"}) {
    const JobConfig job = low_cloud({{"domain", {{"sides", sides}}}});
    const ParticleInit init = insert_particles(job);
    const Simulation one = run_on(job, init, 1, 20000);
    const Simulation three = run_on(job, init, 3, 20000);
    omp_set_num_threads(2);
    EXPECT_GT(one.diagnostics().get("contacts"), 5) << sides;
    expect_same_state(one, three, sides);
    EXPECT_TRUE(one.impacts() == three.impacts()) << sides;
  }
}

// The sweep's chunks are longer than two slabs only on long beds: a strip of 68 slabs,
// 16 chunks of 4 and 5, swept by 1, 2 and 3 threads (chunk heads before the previous
// chunk's tail, threads waiting on heads), periodic and walled.
TEST(Settling, LongChunksGiveTheBitsOfOneThread) {
  for (const std::string sides : {"periodic", "walls"}) {
    const JobConfig job = low_cloud({{"insertion", {{"grid", {60, 3, 4}}, {"base_height", 0.019}}}, {"domain", {{"sides", sides}}}});
    const ParticleInit init = insert_particles(job);
    const Simulation one = run_on(job, init, 1, 16000);
    const int slabs = one.contacts().slabs.count;
    EXPECT_GE(slabs, 4 * Simulation::chunk_count(slabs)) << sides;
    EXPECT_GT(one.diagnostics().get("contacts"), 20) << sides;
    for (const int threads : {2, 3})
      expect_same_state(one, run_on(job, init, threads, 16000), sides + ", " + std::to_string(threads) + " threads");
  }
  omp_set_num_threads(2);
}

// run() sweeps several steps at once where the lists hold for all (Simulation::group_fits):
// each step a slab or two behind the one before, chunk heads and tails as in the single
// sweep, a thread's first chunk later. The bits of single steps, for 2, 3 and 4 steps per
// sweep on 1, 2 and 3 threads, periodic and walled, on the long strip (16 chunks of 4
// and 5 slabs) and on the low cloud (chunks of 2); and the lists never ran late.
TEST(Settling, StepGroupsGiveTheBitsOfSingleSteps) {
  struct Case {
    std::string name;
    JobConfig job;
    std::int64_t steps;
  };
  std::vector<Case> cases;
  for (const std::string sides : {"periodic", "walls"}) {
    cases.push_back({"strip, " + sides,
                     low_cloud({{"insertion", {{"grid", {60, 3, 4}}, {"base_height", 0.019}}}, {"domain", {{"sides", sides}}}}),
                     6001});
    cases.push_back({"cloud, " + sides, low_cloud({{"domain", {{"sides", sides}}}}), 6001});
  }
  for (const Case& c : cases) {
    const ParticleInit init = insert_particles(c.job);
    JobConfig job = c.job;
    job.sim.steps_per_sweep = 1;
    const Simulation single = run_on(job, init, 1, c.steps);
    EXPECT_EQ(single.grouped_steps(), 0) << c.name;
    EXPECT_GE(single.rebuilds(), 3) << c.name;  // groups between rebuilds, single steps near them
    for (const int group : {2, 3, 4})
    // One thread and an uneven split over three (more threads than these cores); two
    // threads are Settling.OneAndTwoThreadsAreBitwiseEqual's.
    for (const int threads : {1, 3}) {
      job.sim.steps_per_sweep = group;
      const Simulation paired = run_on(job, init, threads, c.steps);
      const std::string what = c.name + ", " + std::to_string(group) + " steps per sweep, " + std::to_string(threads) + " threads";
      EXPECT_GT(paired.grouped_steps(), c.steps / 2) << what;
      EXPECT_EQ(paired.late_lists(), 0) << what;
      EXPECT_EQ(paired.rebuilds(), single.rebuilds()) << what;
      EXPECT_EQ(paired.step_index(), c.steps) << what;
      expect_same_state(single, paired, what);
      EXPECT_TRUE(single.impacts() == paired.impacts()) << what;
      EXPECT_TRUE(same_bits(single.state().fz, paired.state().fz)) << what;
      EXPECT_TRUE(same_bits(single.contacts().history.sx, paired.contacts().history.sx)) << what;
    }
  }
  omp_set_num_threads(2);
}

// A snapshot taken in the fall halfway between two list builds: the restored run starts
// the lists' skin bound (Simulation::kick_slab) from where the particles are, and
// rebuilds on the very steps the whole run does.
TEST(Settling, RestoredBetweenBuildsRebuildsWhereTheWholeRunDoes) {
  omp_set_num_threads(2);
  // High enough that all of it is free fall: the bound is tight there (every particle
  // moves alike), so starting it from zero would delay the next build.
  const JobConfig job = low_cloud({{"insertion", {{"base_height", 0.3}}}});
  const ParticleInit init = insert_particles(job);
  // The steps at which `sim` rebuilds its lists while it runs to step `end`.
  auto builds_until = [](Simulation& sim, std::int64_t end) {
    std::vector<std::int64_t> at;
    while (sim.step_index() < end) {
      const std::int64_t r = sim.rebuilds();
      sim.step();
      if (sim.rebuilds() != r) at.push_back(sim.step_index());
    }
    return at;
  };
  Simulation part(job.sim, init);
  std::vector<std::int64_t> early;
  while (early.size() < 4) {
    const std::vector<std::int64_t> more = builds_until(part, part.step_index() + 1);
    early.insert(early.end(), more.begin(), more.end());
  }
  part.run((early[3] - early[2]) / 2);
  Simulation resumed = Simulation::restore(job.sim, part.snapshot());
  Simulation whole(job.sim, init);
  const std::vector<std::int64_t> all = builds_until(whole, part.step_index() + 3000);
  const std::vector<std::int64_t> after = builds_until(resumed, part.step_index() + 3000);
  ASSERT_GT(after.size(), 3u);
  EXPECT_EQ(std::vector<std::int64_t>(all.end() - static_cast<std::ptrdiff_t>(after.size()), all.end()), after);
  expect_same_state(whole, resumed, "restored");
}

// The largest squared move from the list positions that the next drift gives any
// particle, computed from the state as the engine's exact check does (same operations).
double largest_next_move2(const Simulation& sim) {
  const ParticleState& p = sim.state();
  const double dt = sim.config().dt, h = 0.5 * dt;
  double d2max = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    const double m = p.inv_mass[i];
    const double dx = (p.x[i] + dt * (p.vx[i] + h * p.fx[i] * m)) - p.x_ref[i];
    const double dy = (p.y[i] + dt * (p.vy[i] + h * p.fy[i] * m)) - p.y_ref[i];
    const double dz = (p.z[i] + dt * (p.vz[i] + h * p.fz[i] * m)) - p.z_ref[i];
    d2max = std::max(d2max, dx * dx + dy * dy + dz * dz);
  }
  return d2max;
}

// The lists are rebuilt at a step exactly when its drift would take a particle more than
// half the skin from its list position: the per-slab bound of kick_slab only spares the
// check, it never changes a decision. From the start and after a restore between builds
// (the bound's start value), through the fall and the impact.
TEST(Settling, ListsRebuildExactlyWhenADriftWouldPassHalfTheSkin) {
  omp_set_num_threads(2);
  // The service's mid-run job (its crash test found a restore whose bound started one
  // drift short, and so rebuilt a step late).
  const JobConfig job = small_job({{"insertion", {{"grid", {10, 10, 8}}, {"base_height", 0.03}}}});
  const ParticleInit init = insert_particles(job);
  double r_max = 0;
  for (const double r : init.radius) r_max = std::max(r_max, r);
  const double half_skin = 0.5 * job.sim.skin * r_max;
  Simulation sim(job.sim, init);
  int rebuilds = 0;
  auto check_steps = [&](Simulation& s, int steps) {
    for (int k = 0; k < steps; ++k) {
      const bool due = largest_next_move2(s) > half_skin * half_skin;
      const std::int64_t before = s.rebuilds();
      s.step();
      ASSERT_EQ(s.rebuilds() - before, due ? 1 : 0) << "step " << s.step_index();
      rebuilds += due;
    }
  };
  for (int part = 0; part < 6; ++part) {
    check_steps(sim, 4000);
    Simulation resumed = Simulation::restore(job.sim, sim.snapshot());
    check_steps(resumed, 2000);
  }
  EXPECT_GT(rebuilds, 100);
}

// The lists' skin check (kick_slab: a bound on the moves since the build, exact only near
// half the skin) never lets a touching pair go unlisted: a falling and colliding cloud,
// every touching pair found by brute force among the listed ones, every 20th step.
TEST(Settling, EveryTouchingPairIsListedThroughTheRun) {
  omp_set_num_threads(2);
  const JobConfig job = low_cloud();
  Simulation sim(job.sim, insert_particles(job));
  const Domain& dom = job.sim.domain;
  std::size_t touching = 0;
  for (int check = 0; check < 1000; ++check) {
    sim.run(20);
    const ParticleState& p = sim.state();
    const ContactList& l = sim.contacts();
    std::set<std::pair<std::uint32_t, std::uint32_t>> listed;
    for (std::size_t c = 0; c < l.size(); ++c)
      listed.insert(std::minmax(l.owner[c], l.partner[c]));
    for (std::uint32_t i = 0; i < p.size(); ++i)
      for (std::uint32_t j = i + 1; j < p.size(); ++j) {
        double dx = p.x[j] - p.x[i], dy = p.y[j] - p.y[i];
        const double dz = p.z[j] - p.z[i];
        if (dom.sides == Sides::periodic) {
          dx -= dom.size_x * std::round(dx / dom.size_x);
          dy -= dom.size_y * std::round(dy / dom.size_y);
        }
        const double reach = p.radius[i] + p.radius[j];
        if (dx * dx + dy * dy + dz * dz >= reach * reach) continue;
        ++touching;
        ASSERT_TRUE(listed.count({i, j})) << "pair " << i << ", " << j << " touching but not listed, step "
                                          << sim.step_index();
      }
  }
  EXPECT_GT(sim.rebuilds(), 10);
  EXPECT_GT(touching, 2000u);
}

// Check 7, sharpened: the ledger is exact for velocity Verlet (trapezoidal work), so
// damped bounces of frictionless spheres on the ground book their loss to round-off.
TEST(Settling, DampedBouncesBookTheirLossExactly) {
  omp_set_num_threads(1);
  const JobConfig job = small_job({{"insertion", {{"grid", {2, 2, 1}}, {"velocity", 0.0}}},
                                   {"domain", {{"sides", "walls"}}},
                                   {"material", {{"friction", 0.0}}}});
  Simulation sim(job.sim, insert_particles(job));
  sim.run(static_cast<std::int64_t>(0.35 / job.sim.dt));
  const Diagnostics d = sim.diagnostics();
  EXPECT_GT(d.get("dissipated_normal_damping"), 0.5 * sim.initial_energy());
  EXPECT_LT(std::fabs(d.get("energy_residual_relative")), 1e-9);
  test::figure("check7.bounce_ledger_residual", d.get("energy_residual_relative"));
}

// Every instruction-set path the CPU has gives the bits of the scalar path: a short
// frictional settle (and a frictionless one, and one with rolling resistance and
// Kuwabara-Kono damping) on walls and periodic sides, the final state compared bitwise.
TEST(SimdPaths, SettleGivesTheSameBitsOnEveryPath) {
  const std::vector<std::pair<std::string, nlohmann::json>> cases = {
      {"frictional, periodic", {{"material", {{"friction", 0.3}}}}},
      {"frictional, walls", {{"material", {{"friction", 0.3}}}, {"domain", {{"sides", "walls"}}}}},
      {"frictionless", {{"material", {{"friction", 0.0}}}}},
      {"rolling, kuwabara-kono",
       {{"material", {{"friction", 0.4}, {"rolling_friction", 0.05}}},
        {"contact", {{"rolling", {{"model", "constant_torque"}}}, {"damping", {{"model", "kuwabara_kono"}}}}}}},
  };
  for (const auto& [name, extra] : cases) {
    JobConfig job = low_cloud(extra);
    const ParticleInit init = insert_particles(job);
    job.sim.simd = SimdPath::scalar;
    const Simulation plain = run_on(job, init, 2, 20000);
    EXPECT_EQ(plain.simd_path(), SimdPath::scalar);
    EXPECT_GT(plain.diagnostics().get("contacts"), 5) << name;
    for (SimdPath path : simd_paths()) {
      job.sim.simd = path;
      const Simulation vec = run_on(job, init, 2, 20000);
      const std::string what = name + ", " + simd_name(path);
      EXPECT_EQ(vec.simd_path(), path) << what;
      expect_same_state(vec, plain, what);
      EXPECT_TRUE(same_bits(vec.state().diss_normal, plain.state().diss_normal)) << what;
      EXPECT_TRUE(same_bits(vec.state().wz, plain.state().wz)) << what;
      EXPECT_TRUE(same_bits(vec.contacts().history.sx, plain.contacts().history.sx)) << what;
      EXPECT_TRUE(same_bits(vec.contacts().wall_history.fz, plain.contacts().wall_history.fz)) << what;
      // The impact statistics: the same first touches, counted the same on every path.
      EXPECT_GT(plain.impacts().total(ImpactKind::pair) + plain.impacts().total(ImpactKind::wall), 10u) << what;
      EXPECT_TRUE(vec.impacts() == plain.impacts()) << what;
    }
  }
}
