#include "bench_command.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "frazil/bench/cases.hpp"
#include "frazil/simulation.hpp"

namespace frazil::apps {

namespace {

struct Options {
  std::vector<std::string> cases;
  std::vector<int> threads{1, 2};
  std::int64_t steps = -1;
  double skin = -1;
  int steps_per_sweep = 0;  // 0: the engine's default
  int repeat = 1;
  std::string input, bed, model = "liggghts", save_final, series;
  bool bandwidth = false, list = false;
  SimdPath simd = SimdPath::automatic;
} opt;

const std::vector<std::string> kDefaultCases = {"dilute135k", "dilute135k-frictionless", "dense135k",
                                                "dense135k-frictionless", "dense135k-moving", "scale8k", "scale32k",
                                                "scale135k", "scale500k"};

// The LIGGGHTS peer series (bench/peers/liggghts/run.py SERIES_HEADER) from our diagnostics.
void series_row(std::FILE* f, const Simulation& sim) {
  const Diagnostics d = sim.diagnostics();
  std::fprintf(f, "%lld,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g\n", static_cast<long long>(sim.step_index()),
               sim.time(), d.get("kinetic_energy_translational"), d.get("kinetic_energy_rotational"),
               d.get("mean_speed"), d.get("max_speed"), d.get("bed_height_max"), d.get("packing_fraction"),
               d.get("coordination_number"));
}

struct RunResult {
  double seconds = 0, rate = 0;
};

RunResult run_one(const std::string& name, int threads) {
  bench::CaseOptions co;
  co.input = opt.input;
  co.bed = opt.bed;
  co.liggghts = opt.model == "liggghts";
  co.steps = opt.steps;
  omp_set_num_threads(threads);
  bench::reset_peak_rss();
  const auto w0 = std::chrono::steady_clock::now();
  bench::Case c = bench::make_case(name, co);
  if (opt.skin >= 0) c.config.skin = opt.skin;
  c.config.steps_per_sweep = opt.steps_per_sweep;
  c.config.simd = opt.simd;
  auto sim = std::make_unique<Simulation>(c.config, c.init);
  c.init = ParticleInit{};
  const double n = static_cast<double>(sim->state().size());
  const std::int64_t rebuilds0 = sim->rebuilds();
  std::FILE* series = nullptr;
  if (!opt.series.empty()) {
    series = std::fopen(opt.series.c_str(), "w");
    if (!series) throw std::runtime_error("cannot write '" + opt.series + "'");
    std::fprintf(series, "step,time_s,ke_trans_J,ke_rot_J,mean_speed_m_s,max_speed_m_s,zmax_plus_R_m,packing_fraction,coordination\n");
    series_row(series, *sim);
  }
  const auto t0 = std::chrono::steady_clock::now();
  // Runs of more than 10,000 steps (the whole settles) report progress to stderr every
  // tenth: where the time goes along a settle, and when it will end (at the last tenth's
  // pace: a settle's steps get dearer as the bed forms, then stay so).
  const std::int64_t block = series ? 200 : c.steps;
  const std::int64_t tenth = c.steps > 10000 ? c.steps / 10 : c.steps;
  std::int64_t next_report = tenth;
  double last_report = 0;
  std::int64_t last_rebuilds = rebuilds0;
  for (std::int64_t k = 0; k < c.steps;) {
    const std::int64_t todo = std::min({block - k % block, c.steps - k, next_report - k});
    sim->run(todo);
    k += todo;
    if (series && k % 200 == 0) series_row(series, *sim);
    if (k == next_report && k < c.steps) {
      const double now = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::fprintf(stderr, "# %s: step %lld of %lld, %.1f s (this tenth %.1f s, %lld rebuilds), ETA %.0f s\n",
                   name.c_str(), static_cast<long long>(k), static_cast<long long>(c.steps), now, now - last_report,
                   static_cast<long long>(sim->rebuilds() - last_rebuilds),
                   (now - last_report) / tenth * (c.steps - k));
      last_report = now;
      last_rebuilds = sim->rebuilds();
      next_report += tenth;
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
  if (series) std::fclose(series);
  const std::size_t peak = bench::peak_rss_bytes();
  const double rate = n * c.steps / seconds;
  const StepTraffic tr = sim->traffic();
  std::printf("frazil %s %d %.0f %lld %.4f %.6g %.2f %lld %.1f %.0f %.0f\n", name.c_str(), threads, n,
              static_cast<long long>(c.steps), seconds, rate, 1e9 / rate, static_cast<long long>(sim->rebuilds() - rebuilds0),
              peak / 1048576.0, peak / n, tr.bytes / n);
  std::fflush(stdout);
  const Diagnostics d = sim->diagnostics();
  std::fprintf(stderr, "# %s: %s; setup+run %.2f s; contacts %.0f (coordination %.3f), pairs listed %.0f, "
               "traffic %.0f B/particle-step = %.2f GB/s at this rate; %lld of %lld steps in groups "
               "(up to %d steps per sweep, 0: automatic), lists late %lld times; simd %s\n",
               name.c_str(), c.what.c_str(), wall, d.get("contacts"), d.get("coordination_number"),
               d.get("pairs_listed"), tr.bytes / n, tr.bytes * c.steps / seconds / 1e9,
               static_cast<long long>(sim->grouped_steps()), static_cast<long long>(c.steps),
               sim->steps_per_sweep(), static_cast<long long>(sim->late_lists()), simd_name(sim->simd_path()));
  if (!opt.save_final.empty()) {
    bench::Bed bed;
    const ParticleState& s = sim->state();
    bed.particles.x = sim->by_id(s.x);
    bed.particles.y = sim->by_id(s.y);
    bed.particles.z = sim->by_id(s.z);
    bed.particles.vx = sim->by_id(s.vx);
    bed.particles.vy = sim->by_id(s.vy);
    bed.particles.vz = sim->by_id(s.vz);
    bed.particles.radius = sim->by_id(s.radius);
    bed.size_x = c.config.domain.size_x;
    bed.size_y = c.config.domain.size_y;
    for (std::size_t i = 0; i < bed.particles.size(); ++i) {  // wrap into [0, size)
      bed.particles.x[i] -= bed.size_x * std::floor(bed.particles.x[i] / bed.size_x);
      bed.particles.y[i] -= bed.size_y * std::floor(bed.particles.y[i] / bed.size_y);
    }
    bench::write_bed(opt.save_final, bed,
                     "frazil-engine bench " + name + " (model " + opt.model + "), state at step " +
                         std::to_string(sim->step_index()));
    std::fprintf(stderr, "# wrote %s\n", opt.save_final.c_str());
  }
  return {seconds, rate};
}

}  // namespace

CLI::App* add_bench_command(CLI::App& app) {
  CLI::App* b = app.add_subcommand("bench", "Run the named throughput cases and print their figures (docs/performance.md)");
  b->add_option("CASES", opt.cases, "Cases (default: the dilute and dense phases, both models, and the scaling series); --list names them");
  b->add_option("--case", opt.cases, "A case (repeatable; same as CASES)");
  b->add_option("--threads", opt.threads, "Thread counts to run each case with (default 1 2)");
  b->add_option("--steps", opt.steps, "Override the case's step count")->check(CLI::PositiveNumber);
  b->add_option("--skin", opt.skin, "Verlet skin as a fraction of the largest radius (default: the job default, 0.05)")
      ->check(CLI::Range(0.0, 2.0));
  b->add_option("--steps-per-sweep", opt.steps_per_sweep,
                "Most steps one sweep over the slabs may run (default: 3 on beds larger than the cache, "
                "else 1; 1: every step its own sweep; the same bits either way)")
      ->check(CLI::Range(1, Simulation::kMaxStepsPerSweep));
  b->add_option("--repeat", opt.repeat, "Runs per case and thread count, each from the same state")->check(CLI::PositiveNumber);
  b->add_option("--input", opt.input, "Start from this HDF5 state (positions, radii, velocities, attribute box)");
  b->add_option("--bed", opt.bed, "Settled 8,000-sphere bed the dense cases tile (default bench/data/settle8k_bed.h5)");
  b->add_option("--model", opt.model, "liggghts (normal force kept, tangential dashpot; the peer's physics) | frazil (job defaults)")
      ->check(CLI::IsMember({"liggghts", "frazil"}));
  b->add_option("--save-final", opt.save_final, "Write the final state (id order) as an HDF5 bed");
  b->add_option("--series", opt.series, "Write a CSV series every 200 steps (the LIGGGHTS peer's columns)");
  b->add_flag("--bandwidth", opt.bandwidth, "Also measure the memory bandwidth (triad, 1 and 2 threads)");
  b->add_flag("--list", opt.list, "List the cases and exit");
  return b;
}

int run_bench_command(SimdPath simd) {
  opt.simd = simd;
  if (opt.list) {
    for (const auto& n : bench::case_names()) std::printf("%s\n%s-frictionless\n", n.c_str(), n.c_str());
    return 0;
  }
  if (opt.cases.empty()) opt.cases = kDefaultCases;
  if (opt.bandwidth) {
    for (int t : {1, 2}) {
      const double bw = bench::triad_bandwidth(t, std::size_t(256) << 20, 5);
      std::printf("bandwidth triad %d threads %.2f GB/s\n", t, bw / 1e9);
    }
  }
  std::printf("# frazil CASE THREADS particles steps seconds particle_steps_per_s ns_per_particle_step "
              "rebuilds peak_rss_MiB peak_bytes_per_particle traffic_bytes_per_particle_step\n");
  std::fflush(stdout);
  try {
    for (const auto& name : opt.cases) {
      for (int t : opt.threads) {
        std::vector<double> rates;
        for (int r = 0; r < opt.repeat; ++r) rates.push_back(run_one(name, t).rate);
        if (opt.repeat > 1) {
          std::sort(rates.begin(), rates.end());
          std::printf("median %s %d %.6g min %.6g max %.6g\n", name.c_str(), t, rates[rates.size() / 2],
                      rates.front(), rates.back());
          std::fflush(stdout);
        }
      }
    }
  } catch (const std::invalid_argument& e) {
    std::fprintf(stderr, "error: bench: %s (see --list)\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: bench: %s\n", e.what());
    return 2;
  }
  return 0;
}

}  // namespace frazil::apps
