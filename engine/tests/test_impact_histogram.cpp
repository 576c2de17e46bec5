// Impact statistics per contact at first touch (proto/impacts.json): the bins, hand-counted
// bounces of one sphere on the ground (constant and Higa restitution), a head-on pair,
// and the windows of a job's result.h5 against a simulation stepped window by window.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "frazil/contact/impact_histogram.hpp"
#include "frazil/insertion.hpp"
#include "frazil/io/h5_file.hpp"
#include "frazil/job.hpp"
#include "frazil/run_driver.hpp"
#include "frazil/simulation.hpp"

namespace fs = std::filesystem;
using namespace frazil;

namespace {

constexpr int kPair = static_cast<int>(ImpactKind::pair), kWall = static_cast<int>(ImpactKind::wall);

nlohmann::json proto_impacts() {
  std::ifstream in(std::string(FRAZIL_PROTO_DIR) + "/impacts.json");
  return nlohmann::json::parse(in);
}

// The one column a count went into between two tallies (-1 if none or several).
int column_added(const std::uint64_t* before, const std::uint64_t* after, int n) {
  int col = -1;
  for (int c = 0; c < n; ++c) {
    if (after[c] == before[c]) continue;
    if (after[c] != before[c] + 1 || col >= 0) return -1;
    col = c;
  }
  return col;
}

// Whether a speed is within `margin` decades of a bin edge (where the realised restitution
// of the steps before, a little off the target, could tip it into the neighbouring bin).
bool near_edge(double v, double margin) {
  const double x = (std::log10(v) - kImpactSpeedExponentMin) * kImpactSpeedPerDecade;
  const double frac = x - std::floor(x);
  return std::min(frac, 1 - frac) < margin * kImpactSpeedPerDecade;
}

// One sphere of radius R dropped from rest with its lowest point h above the ground.
SimConfig drop_config(const RestitutionModel& model) {
  SimConfig c;
  c.particle_restitution = c.wall_restitution = model;
  c.tangential = TangentialModel::none;
  c.domain.size_x = c.domain.size_y = 0.2;
  c.domain.sides = Sides::periodic;
  c.domain.ground = true;
  // The Hertz contact of this sphere on the ground lasts about 1e-4 s (1.6e-4 s at
  // 0.1 m/s): dt = 1e-6 s resolves it in 100 steps or more, so each bounce's realised e
  // is the target's to a fraction of a percent.
  c.dt = 1e-6;
  return c;
}

struct Bounce {
  double speed, e, time;  // impact speed and the e the model gives it (by hand), time of the impact
};

// The bounces by hand: first impact speed sqrt(2 g h); each rebound leaves at e v and
// comes back down at the same speed after a flight of 2 e v / g.
std::vector<Bounce> bounces_by_hand(const RestitutionModel& model, double g, double h, int count) {
  std::vector<Bounce> out;
  double v = std::sqrt(2 * g * h), t = std::sqrt(2 * h / g);
  for (int k = 0; k < count; ++k) {
    const double e = model(std::fmax(v, model.v_min));
    out.push_back({v, e, t});
    t += 2 * e * v / g;
    v *= e;
  }
  return out;
}

// Drops the sphere, steps to the middle of the gap after the `count`-th bounce, and checks
// every first touch: one wall count each, in the speed column and restitution bin of the
// hand-computed impact, and no other count.
void check_bounces(RestitutionModel model, int count, const std::string& what) {
  omp_set_num_threads(1);
  const double r = 0.01, h = 0.04;
  const SimConfig c = drop_config(model);
  ParticleInit init;
  init.x = {0.1}; init.y = {0.1}; init.z = {r + h};
  init.vx = {0}; init.vy = {0}; init.vz = {0};
  init.radius = {r};
  Simulation sim(c, init);
  const std::vector<Bounce> hand = bounces_by_hand(model, c.gravity, h, count + 1);
  const double stop = 0.5 * (hand[count - 1].time + hand[count].time);
  const std::int64_t steps = std::llround(stop / c.dt);
  EXPECT_EQ(sim.impacts().total(ImpactKind::wall), 0u) << what;
  ImpactCounts before = sim.impacts();
  int seen = 0;
  for (std::int64_t n = 0; n < steps; ++n) {
    sim.step();
    const ImpactCounts now = sim.impacts();
    if (now == before) continue;
    ASSERT_LT(seen, count) << what << ": a first touch more than by hand, at t = " << sim.time();
    const Bounce& b = hand[seen];
    EXPECT_NEAR(sim.time(), b.time, 5e-3) << what << ", bounce " << seen + 1;
    const int sc = column_added(before.speed[kWall].data(), now.speed[kWall].data(), kImpactSpeedColumns);
    const int rc = column_added(before.restitution[kWall].data(), now.restitution[kWall].data(), kImpactRestitutionBins);
    const int want = impact_speed_column(b.speed);
    if (near_edge(b.speed, 0.01)) EXPECT_LE(std::abs(sc - want), 1) << what << ", bounce " << seen + 1;
    else EXPECT_EQ(sc, want) << what << ", bounce " << seen + 1 << ": v = " << b.speed;
    // The model's e at the contact's own |v_n|: within 1 % of the hand speed's, and the
    // hand values below are chosen well inside their bins.
    EXPECT_EQ(rc, impact_restitution_bin(b.e)) << what << ", bounce " << seen + 1 << ": e = " << b.e;
    EXPECT_EQ(now.total(ImpactKind::pair), 0u) << what;
    before = now;
    ++seen;
  }
  EXPECT_EQ(seen, count) << what;
  EXPECT_EQ(sim.impacts().total(ImpactKind::wall), static_cast<std::uint64_t>(count)) << what;
  // The diagnostics carry the same counts (the driver's rows are these, window by window).
  EXPECT_TRUE(sim.diagnostics().impacts == sim.impacts()) << what;
  sim.close_impact_window();
  EXPECT_EQ(sim.impacts().total(ImpactKind::wall), 0u) << what;
}

}  // namespace

// The C++ bins are proto/impacts.json's (the cross-language check of the edge values is
// tests/service/test_contract.py, against the edges result.h5 records).
TEST(ImpactHistogram, BinsAreThoseOfProtoImpactsJson) {
  const nlohmann::json doc = proto_impacts();
  const auto& s = doc["speed"];
  EXPECT_EQ(s["exponent_min"].get<int>(), kImpactSpeedExponentMin);
  EXPECT_EQ(s["exponent_max"].get<int>(), kImpactSpeedExponentMax);
  EXPECT_EQ(s["per_decade"].get<int>(), kImpactSpeedPerDecade);
  EXPECT_EQ(s["bins"].get<int>(), kImpactSpeedBins);
  EXPECT_EQ(s["columns"].get<int>(), kImpactSpeedColumns);
  EXPECT_EQ(s["unit"], "m/s");
  const auto& r = doc["restitution"];
  EXPECT_EQ(r["bins"].get<int>(), kImpactRestitutionBins);
  EXPECT_EQ(r["columns"].get<int>(), kImpactRestitutionBins);
  EXPECT_EQ(r["min"].get<double>(), 0.0);
  EXPECT_EQ(r["max"].get<double>(), 1.0);
  ASSERT_EQ(doc["kinds"].size(), static_cast<std::size_t>(kImpactKinds));
  EXPECT_EQ(doc["kinds"][kPair]["name"], "pair");
  EXPECT_EQ(doc["kinds"][kWall]["name"], "wall");
  for (int k = 0; k < kImpactKinds; ++k) EXPECT_EQ(doc["kinds"][k]["name"], kImpactKindNames[k]) << k;

  const auto& se = impact_speed_edges();
  for (int k = 0; k <= kImpactSpeedBins; ++k)
    EXPECT_NEAR(se[k], std::pow(10.0, -4 + k / 10.0), 1e-15 * se[k]) << k;
  EXPECT_EQ(se.front(), 1e-4);
  EXPECT_EQ(se.back(), 10.0);
  EXPECT_EQ(impact_speed_column(0.0), 0);
  EXPECT_EQ(impact_speed_column(0.99e-4), 0);
  EXPECT_EQ(impact_speed_column(1e-4), 1);
  EXPECT_EQ(impact_speed_column(0.5), 37);  // [10^-0.4, 10^-0.3) = [0.398, 0.501)
  EXPECT_EQ(impact_speed_column(9.99), 50);
  EXPECT_EQ(impact_speed_column(10.0), 51);
  EXPECT_EQ(impact_speed_column(1e3), 51);
  EXPECT_EQ(impact_speed_column(std::nan("")), 0);
  const auto& re = impact_restitution_edges();
  EXPECT_EQ(re[10], 0.5);
  EXPECT_EQ(impact_restitution_bin(0.0), 0);
  EXPECT_EQ(impact_restitution_bin(0.049), 0);
  EXPECT_EQ(impact_restitution_bin(0.05), 1);
  EXPECT_EQ(impact_restitution_bin(0.62), 12);
  EXPECT_EQ(impact_restitution_bin(1.0), 19);  // e == 1 in the last bin
}

// One sphere bouncing on the ground with e = 0.5: impact speeds 0.886, 0.443, 0.221,
// 0.111 m/s, each in the middle of its bin; the e bin is [0.5, 0.55).
TEST(ImpactHistogram, ABouncingSphereIsCountedByHandWithConstantRestitution) {
  const RestitutionModel m = RestitutionModel::parse({{"model", "constant"}, {"e", 0.5}});
  check_bounces(m, 4, "constant e = 0.5");
}

// The same with Higa's profile, e_max = 0.89, v_c = 0.6: impacts at 0.886, 0.738 and
// 0.645 m/s (above v_c: e = 0.833, 0.874, 0.888), then 0.573 m/s (below: e = e_max).
TEST(ImpactHistogram, ABouncingSphereIsCountedByHandWithHigaRestitution) {
  const double e_max = 0.89, v_c = 0.6;
  const RestitutionModel m = RestitutionModel::parse({{"model", "higa"}, {"e_max", e_max}, {"v_c", v_c}});
  const std::vector<Bounce> hand = bounces_by_hand(m, 9.81, 0.04, 4);
  ASSERT_GT(hand[2].speed, v_c);
  ASSERT_LT(hand[3].speed, v_c);
  EXPECT_LT(hand[0].e, e_max);
  EXPECT_EQ(hand[3].e, e_max);
  EXPECT_EQ(impact_restitution_bin(hand[0].e), 16);  // [0.80, 0.85)
  EXPECT_EQ(impact_restitution_bin(hand[3].e), 17);  // [0.85, 0.90)
  check_bounces(m, 4, "higa e_max = 0.89, v_c = 0.6");
}

// Two spheres head-on at 0.3 m/s (no gravity, no ground): one pair contact, counted at
// 0.3 m/s with the e of the model, no wall contact.
TEST(ImpactHistogram, AHeadOnPairIsOnePairImpact) {
  omp_set_num_threads(2);
  SimConfig c;
  c.particle_restitution = RestitutionModel::parse({{"model", "constant"}, {"e", 0.7}});
  c.tangential = TangentialModel::none;
  c.gravity = 0;
  c.domain.size_x = c.domain.size_y = 0.2;
  c.domain.ground = false;
  c.dt = 1e-6;
  const double r = 0.01, v = 0.3;
  ParticleInit init;
  init.x = {0.1 - r - 1e-4, 0.1 + r + 1e-4}; init.y = {0.1, 0.1}; init.z = {0.1, 0.1};
  init.vx = {v / 2, -v / 2}; init.vy = {0, 0}; init.vz = {0, 0};
  init.radius = {r, r};
  Simulation sim(c, init);
  sim.run(3000);  // 3 ms: they meet at 0.7 ms, touch for about 0.2 ms, and are apart again
  const ImpactCounts n = sim.impacts();
  EXPECT_EQ(n.total(ImpactKind::pair), 1u);
  EXPECT_EQ(n.total(ImpactKind::wall), 0u);
  EXPECT_EQ(n.speed[kPair][impact_speed_column(v)], 1u);  // |v_n| = 0.3: [0.251, 0.316)
  EXPECT_EQ(n.restitution[kPair][impact_restitution_bin(0.7)], 1u);
  const std::vector<double> vx = sim.by_id(sim.state().vx);
  EXPECT_LT(vx[0], 0);  // rebounded: apart
  EXPECT_GT(vx[1], 0);
}

// result.h5 /impacts: one row per /series row, the row at t counting the contacts first
// touched in (t_prev, t]: a simulation stepped window by window, closing each, gives the
// same rows; the datasets have the documented shapes and attributes.
TEST(ImpactHistogram, ResultRowsAreTheWindowsOfTheDiagnostics) {
  omp_set_num_threads(2);
  const JobConfig job = parse_job({{"insertion", {{"grid", {6, 6, 4}}, {"base_height", 0.02}}},
                                   {"time", {{"duration", 0.1}}},
                                   {"output", {{"diagnostics_every", 700}, {"snapshot_interval", 0.1}}}});
  const fs::path out = fs::temp_directory_path() / "frazil-impacts-windows";
  fs::remove_all(out);
  RunOptions opt;
  opt.out_dir = out.string();
  opt.progress = false;
  ASSERT_EQ(run_job(job, opt), RunOutcome::finished);

  Simulation sim(job.sim, insert_particles(job));
  std::vector<ImpactCounts> rows{sim.impacts()};
  sim.close_impact_window();
  const std::int64_t total = job.total_steps(), every = job.output.diagnostics_every;
  ASSERT_NE(total % every, 0);  // a short last window too
  while (sim.step_index() < total) {
    sim.run(std::min(every, total - sim.step_index()));
    rows.push_back(sim.impacts());
    sim.close_impact_window();
  }

  h5::Handle f = h5::open_file((out / "result.h5").string());
  h5::Handle g = h5::open_group(f, "impacts");
  EXPECT_EQ(h5::attr_string(g, "definition"), "proto/impacts.json");
  EXPECT_EQ(h5::attr_string(g, "speed_unit"), "m/s");
  const std::vector<double> time = h5::read_doubles(g, "time");
  EXPECT_TRUE(time == h5::read_doubles(f, "series/time"));
  ASSERT_EQ(time.size(), rows.size());
  std::uint64_t pairs = 0, walls = 0;
  const char* kinds[] = {"pair", "wall"};
  for (int k = 0; k < kImpactKinds; ++k) {
    std::vector<hsize_t> ds, dr;
    const auto speed = h5::read_u64(g, std::string(kinds[k]) + "/speed", &ds);
    const auto rest = h5::read_u64(g, std::string(kinds[k]) + "/restitution", &dr);
    ASSERT_EQ(ds, (std::vector<hsize_t>{rows.size(), 52}));
    ASSERT_EQ(dr, (std::vector<hsize_t>{rows.size(), 20}));
    for (std::size_t w = 0; w < rows.size(); ++w) {
      for (int c = 0; c < kImpactSpeedColumns; ++c)
        EXPECT_EQ(speed[w * kImpactSpeedColumns + c], rows[w].speed[k][c]) << kinds[k] << " row " << w << " col " << c;
      for (int c = 0; c < kImpactRestitutionBins; ++c)
        EXPECT_EQ(rest[w * kImpactRestitutionBins + c], rows[w].restitution[k][c]) << kinds[k] << " row " << w;
    }
    for (std::uint64_t n : speed) (k == 0 ? pairs : walls) += n;
  }
  EXPECT_GT(pairs, 20u);  // the cloud lands and packs: many contacts of both kinds
  EXPECT_GT(walls, 20u);
  fs::remove_all(out);
}
