#include "frazil/run_driver.hpp"

#include <omp.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "frazil/insertion.hpp"
#include "frazil/io/checkpoint.hpp"
#include "frazil/io/provenance.hpp"
#include "frazil/io/result_writer.hpp"
#include "frazil/landing_forecast.hpp"
#include "frazil/progress_trace.hpp"
#include "frazil/settle_cost_profile.hpp"
#include "frazil/simd.hpp"

namespace fs = std::filesystem;

namespace frazil {

namespace {

using Clock = std::chrono::steady_clock;

std::string duration_text(double s) {
  char buf[32];
  if (s < 60) std::snprintf(buf, sizeof buf, "%.0fs", s);
  else if (s < 3600) std::snprintf(buf, sizeof buf, "%dm%02ds", int(s) / 60, int(s) % 60);
  else std::snprintf(buf, sizeof buf, "%dh%02dm", int(s) / 3600, (int(s) % 3600) / 60);
  return buf;
}

std::int64_t interval_steps(double interval, double dt) {
  return interval > 0 ? std::max<std::int64_t>(1, std::llround(interval / dt)) : 0;
}

// This process's segment of the run, after the segments before it (a resume's checkpoint).
RunSegment begin_segment(const char* kind, const Simulation& sim, const RunOptions& opt) {
  RunSegment g;
  g.kind = kind;
  g.worker_id = opt.worker_id;
  g.host = host_name();
  g.simd = simd_name(sim.simd_path());
  g.threads = omp_get_max_threads();
  g.started = utc_now();
  g.first_step = g.last_step = sim.step_index();
  return g;
}

RunOutcome drive(const JobConfig& job, Simulation& sim, Series& series, ResultWriter& writer,
                 const RunOptions& opt, Provenance provenance, const char* kind) {
  const std::int64_t total = job.total_steps();
  const std::int64_t diag_every = job.output.diagnostics_every;
  const std::int64_t snap_every = interval_steps(job.output.snapshot_interval, job.sim.dt);
  const std::int64_t ckpt_every = interval_steps(job.output.checkpoint_interval, job.sim.dt);
  const std::string ckpt = opt.out_dir + "/checkpoint.h5";
  const auto t0 = Clock::now();
  auto last_print = t0;
  const std::int64_t first_step = sim.step_index();
  const double n = static_cast<double>(sim.state().size());
  ProgressMeter meter(first_step, total, job.sim.dt, t0);
  if (auto profile = SettleCostProfile::for_job(job)) meter.set_cost_profile(std::move(*profile));
  ProgressTrace trace{first_step, total, job.sim.dt, {}};
  const bool tracing = !opt.progress_trace.empty();
  auto since_start = [&](Clock::time_point t) { return std::chrono::duration<double>(t - t0).count(); };
  {
    const LandingForecast f = forecast_landing(sim.state(), sim.config());
    if (tracing) trace.landing(first_step, 0.0, f);
    meter.set_landing(first_step, f, t0);
  }
  auto elapsed = [&] { return since_start(Clock::now()); };
  provenance.segments.push_back(begin_segment(kind, sim, opt));
  auto record = [&]() -> const Provenance& {
    provenance.segments.back().last_step = sim.step_index();
    provenance.segments.back().wall_seconds = elapsed();
    return provenance;
  };

  // Every step something observes (diagnostics, snapshots, checkpoints, the observer's
  // own period, the test triggers, the last) ends an advance; between them Simulation::run
  // sweeps the steps in groups where the lists allow (the same bits as single steps). An
  // advance is at most kMostSteps long, so that the stop flag and the progress lines stay
  // as prompt as they were (64 steps of the paper case are a fifth of a second).
  constexpr std::int64_t kMostSteps = 64;
  auto observed = [&](std::int64_t k) {
    return k >= total || k % diag_every == 0 || (snap_every && k % snap_every == 0) ||
           (ckpt_every && k % ckpt_every == 0) || k == opt.crash_at_step || k == opt.stop_at_step ||
           (opt.on_step && (opt.on_step_every <= 1 || k % opt.on_step_every == 0));
  };
  while (sim.step_index() < total) {
    std::int64_t advance = 1;
    while (advance < kMostSteps && !observed(sim.step_index() + advance)) ++advance;
    sim.run(advance);
    const std::int64_t k = sim.step_index();
    const auto now = Clock::now();
    meter.update(k, now);
    if (tracing) trace.update(k, since_start(now));
    if (meter.wants_landing(now)) {
      const LandingForecast f = forecast_landing(sim.state(), sim.config());
      if (tracing) trace.landing(k, since_start(now), f);
      meter.set_landing(k, f, now);
    }
    if (opt.on_step) opt.on_step(sim, meter);
    if (k % diag_every == 0 || k == total) {
      const Diagnostics d = sim.diagnostics();
      series.append(d);
      if (opt.on_diagnostics) opt.on_diagnostics(sim, d);
      sim.close_impact_window();  // the row's impact statistics are its window's
    }
    if ((snap_every && k % snap_every == 0) || k == total) {
      writer.write_snapshot(sim);
      if (opt.on_file) opt.on_file(ResultWriter::snapshot_name(k));
    }
    if (k == opt.crash_at_step) std::_Exit(137);
    const bool stop = (opt.stop && opt.stop->load()) || k == opt.stop_at_step;
    if ((ckpt_every && k % ckpt_every == 0 && k != total) || stop) {
      write_checkpoint(ckpt, job, sim, series, false, record());
      if (opt.on_file) opt.on_file("checkpoint.h5");
    }
    if (stop) {
      if (opt.progress)
        std::fprintf(stderr, "[frazil] stopped at step %lld; checkpoint written. Continue with: frazil-engine resume %s\n",
                     static_cast<long long>(k), opt.out_dir.c_str());
      return RunOutcome::interrupted;
    }
    if (opt.progress && std::chrono::duration<double>(Clock::now() - last_print).count() > 2.0) {
      last_print = Clock::now();
      const double rate = meter.steps_per_s(k), eta = meter.eta_s(k);
      std::fprintf(stderr, "[frazil] step %lld/%lld (%.1f%%)  t = %.4f s  %.2f M particle-steps/s  ETA %s\n",
                   static_cast<long long>(k), static_cast<long long>(total), 100.0 * k / total, sim.time(),
                   rate * n / 1e6, eta < 0 ? "unknown" : duration_text(eta).c_str());
    }
  }
  const double wall = elapsed();
  if (tracing) trace.save(opt.progress_trace);
  writer.finish(series, sim, wall, record());
  write_checkpoint(ckpt, job, sim, series, true, provenance);
  if (opt.on_file) {
    opt.on_file("checkpoint.h5");
    opt.on_file("result.h5");
    opt.on_file("result.xdmf");
  }
  if (opt.progress)
    std::fprintf(stderr, "[frazil] finished %lld steps of %.0f particles in %s (%.2f M particle-steps/s); results in %s\n",
                 static_cast<long long>(total), n, duration_text(elapsed()).c_str(),
                 (total - first_step) * n / std::max(elapsed(), 1e-9) / 1e6, writer.result_path().c_str());
  return RunOutcome::finished;
}

void write_text(const std::string& path, const std::string& text) {
  std::FILE* f = std::fopen(path.c_str(), "w");
  if (!f) return;
  std::fwrite(text.data(), 1, text.size(), f);
  std::fclose(f);
}

// The filled document the run follows, beside its results, and its restitution profiles
// and labels (restitution.json: what the viewer draws, from the one implementation of
// e(v0); issue 30).
void write_job_json(const std::string& out_dir, const JobConfig& job) {
  write_text(out_dir + "/job.json", job.document.dump(2) + "\n");
  write_text(out_dir + "/restitution.json", restitution_profiles(job).dump() + "\n");
}

// The document without what a continuation may change.
nlohmann::json without_extension_fields(nlohmann::json doc) {
  doc.erase("name");
  if (doc.contains("time") && doc["time"].is_object()) doc["time"].erase("duration");
  return doc;
}

// The dotted path of the first field in which two documents differ ("" if none), so that
// a refusal says what to undo.
std::string first_difference(const nlohmann::json& a, const nlohmann::json& b, const std::string& prefix = "") {
  if (!a.is_object() || !b.is_object()) return a == b ? "" : (prefix.empty() ? "(document)" : prefix);
  for (const auto* side : {&a, &b})
    for (auto it = side->begin(); it != side->end(); ++it) {
      const std::string path = prefix.empty() ? it.key() : prefix + "." + it.key();
      if (!a.contains(it.key()) || !b.contains(it.key())) return path;
      const std::string inner = first_difference(a[it.key()], b[it.key()], path);
      if (!inner.empty()) return inner;
    }
  return "";
}

// The job's set-up with this run's engine options.
SimConfig with_options(SimConfig c, const RunOptions& opt) {
  c.steps_per_sweep = opt.steps_per_sweep;
  c.simd = opt.simd;
  return c;
}

}  // namespace

RunOutcome run_job(const JobConfig& job, const RunOptions& opt) {
  // Everything that can reject the job happens before anything is written.
  const ParticleInit init = prepare_particles(job);
  if (fs::exists(opt.out_dir + "/checkpoint.h5") || fs::exists(opt.out_dir + "/result.h5"))
    throw JobError("--out", "'" + opt.out_dir + "' already holds a run; continue it with 'frazil-engine resume " +
                                opt.out_dir + "' or choose another directory");
  Simulation sim(with_options(job.sim, opt), init);
  fs::create_directories(opt.out_dir);
  write_job_json(opt.out_dir, job);
  ResultWriter writer(opt.out_dir, job);
  Series series;
  const Diagnostics d0 = sim.diagnostics();
  series.append(d0);
  if (opt.on_diagnostics) opt.on_diagnostics(sim, d0);
  sim.close_impact_window();
  writer.write_snapshot(sim);
  if (opt.on_file) opt.on_file(ResultWriter::snapshot_name(sim.step_index()));
  if (opt.progress)
    std::fprintf(stderr, "[frazil] %s: %zu particles, %lld steps of %.3g s\n", job.name.c_str(), init.size(),
                 static_cast<long long>(job.total_steps()), job.sim.dt);
  return drive(job, sim, series, writer, opt, Provenance{}, "run");
}

void check_extension(const nlohmann::json& parent, std::int64_t parent_step, const JobConfig& extension) {
  const std::string field = first_difference(without_extension_fields(parent), without_extension_fields(extension.document));
  if (!field.empty())
    throw JobError(field, "a continuation changes only time.duration (and name); to change " + field +
                              ", branch from the job instead (insertion.from_job)");
  if (extension.total_steps() < parent_step) {
    std::ostringstream why;
    why.precision(6);
    why << extension.duration << " s ends before the run it continues, which reached t = " << parent_step * extension.sim.dt
        << " s; a continuation runs on from there";
    throw JobError("time.duration", why.str());
  }
}

RunOutcome resume_job(const RunOptions& opt, const JobConfig* extension) {
  const std::string ckpt = opt.out_dir + "/checkpoint.h5";
  if (!fs::exists(ckpt)) throw JobError("DIR", "no checkpoint in '" + opt.out_dir + "'; start a run with 'frazil-engine run'");
  Checkpoint c = read_checkpoint(ckpt);
  const nlohmann::json parent = nlohmann::json::parse(c.job_document);
  const std::int64_t step = c.snapshot.step;
  const bool extend = c.finished && extension != nullptr && extension->total_steps() != step;
  if (extend) check_extension(parent, step, *extension);
  const JobConfig job = extend ? *extension : parse_job(parent);
  if (c.finished && !extend && fs::exists(opt.out_dir + "/result.h5")) {
    if (opt.progress) std::fprintf(stderr, "[frazil] '%s' has already finished\n", opt.out_dir.c_str());
    return RunOutcome::finished;
  }
  Simulation sim = Simulation::restore(with_options(job.sim, opt), std::move(c.snapshot));
  ResultWriter writer(opt.out_dir, job);
  if (c.finished && !extend) {
    // The final checkpoint without its result: a job whose last status was lost, handed out
    // again with the checkpoint and snapshots its worker had shipped. Its work is done: the
    // result is assembled again from them (the wall time is not known here: 0).
    writer.finish(c.series, sim, 0.0, c.provenance);
    if (opt.on_file) {
      opt.on_file("result.h5");
      opt.on_file("result.xdmf");
    }
    if (opt.progress) std::fprintf(stderr, "[frazil] '%s' had finished; result.h5 assembled again\n", opt.out_dir.c_str());
    return RunOutcome::finished;
  }
  writer.discard_snapshots_after(step);
  Series series = std::move(c.series);
  if (extend) {
    // A new run folder: its own document, and the state it starts from as its first
    // snapshot (the parent's earlier snapshots stay in the parent's result.h5).
    write_job_json(opt.out_dir, job);
    writer.write_snapshot(sim);
    if (opt.on_file) opt.on_file(ResultWriter::snapshot_name(step));
  }
  if (opt.progress)
    std::fprintf(stderr, "[frazil] %s %s at step %lld of %lld\n", extend ? "continuing" : "resuming", job.name.c_str(),
                 static_cast<long long>(step), static_cast<long long>(job.total_steps()));
  return drive(job, sim, series, writer, opt, std::move(c.provenance), extend ? "continue" : "resume");
}

}  // namespace frazil
