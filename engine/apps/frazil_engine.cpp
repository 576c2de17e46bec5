// frazil-engine: the command-line face of the engine core.
#include <omp.h>

#include <atomic>
#include <csignal>
#include <cstdio>
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "bench_command.hpp"
#ifdef FRAZIL_WITH_ZENOH
#include "serve_command.hpp"
#endif
#include "frazil/build_info.hpp"
#include "frazil/contact/cor_table.hpp"
#include "frazil/impact.hpp"
#include "frazil/insertion.hpp"
#include "frazil/io/checkpoint.hpp"
#include "frazil/io/h5_file.hpp"
#include "frazil/job.hpp"
#include "frazil/run_driver.hpp"

namespace {

std::atomic<bool> stop_requested{false};
void on_signal(int) { stop_requested = true; }

// Exit codes: 0 success, 2 bad input (one line on stderr), 3 stopped with a checkpoint,
// 1 anything else (an internal error, also one line).
constexpr int kBadInput = 2, kInterrupted = 3;

frazil::ForceRule parse_rule(const std::string& s) {
  return s == "keep" ? frazil::ForceRule::keep : frazil::ForceRule::cut;
}

double parse_damping(const std::string& model, double b) {
  double out = b;
  if (model != "generalised" && !frazil::damping_exponent(model, out))
    throw frazil::JobError("--damping", "unknown model '" + model + "'");
  return out;
}

nlohmann::json read_json(std::istream& in, const std::string& what) {
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    throw frazil::JobError(what, std::string("not valid JSON: ") + e.what());
  }
}

// The one implementation of the job checks, for the service too (service/frazil_service/
// jobdoc.py runs this on every document it accepts): a verdict per document.
int validate_batch(const std::string& path, double memory_bytes) {
  nlohmann::json docs;
  if (path == "-") {
    docs = read_json(std::cin, "JOB");
  } else {
    std::ifstream in(path);
    if (!in) throw frazil::JobError("JOB", "cannot open '" + path + "'");
    docs = read_json(in, "JOB");
  }
  if (!docs.is_array()) throw frazil::JobError("JOB", "--batch wants a JSON array of jobs");
  nlohmann::json out = nlohmann::json::array();
  for (const nlohmann::json& item : docs) {
    try {
      if (!item.is_object() || !item.contains("job"))
        throw frazil::JobError("JOB", "--batch wants objects {\"job\": {...}, \"input\": FILE}");
      frazil::JobConfig job = frazil::parse_job(item["job"]);
      // The file the service staged for insertion.packing or insertion.from_job.
      if (item.contains("input") && job.insertion.kind == frazil::InsertionSpec::Kind::hdf5 && job.insertion.path.empty())
        job.insertion.path = item["input"].get<std::string>();
      const frazil::ParticleInit init = frazil::prepare_particles(job, memory_bytes);
      const double n = static_cast<double>(init.size());
      const auto [lo, hi] = std::minmax_element(init.z.begin(), init.z.end());
      const double r_max = *std::max_element(init.radius.begin(), init.radius.end());
      const frazil::CostEstimate cost = frazil::estimate_cost(n, job.sim.domain, r_max, *hi - *lo);
      const double bytes = cost.total();
      // A step's time follows the cell grid as well as the particles: the service
      // charges both (issue 27, finding 13).
      const double cells = cost.cells;
      // The restitution profiles and labels: the service plots and labels these, never
      // a copy of e(v0) of its own (issue 30).
      out.push_back({{"ok", true}, {"job", job.document}, {"particles", n}, {"steps", job.total_steps()},
                     {"estimated_bytes", bytes}, {"cells", cells}, {"restitution", frazil::restitution_profiles(job)}});
    } catch (const frazil::JobError& e) {
      out.push_back({{"ok", false}, {"field", e.field()}, {"error", e.why()}});
    }
  }
  std::cout << out.dump() << "\n";
  return 0;
}

}  // namespace

namespace fs = std::filesystem;

// `frazil-engine continue`: the parent's final checkpoint, with time.duration = until, into
// a fresh directory, then resumed there (run_driver.hpp, resume_job with an extension).
int continue_run(const std::string& parent_dir, double until, const frazil::RunOptions& opt) {
  const std::string from = parent_dir + "/checkpoint.h5";
  if (!fs::exists(from)) throw frazil::JobError("DIR", "no checkpoint.h5 in '" + parent_dir + "'; is it a run directory?");
  if (fs::exists(opt.out_dir + "/checkpoint.h5") || fs::exists(opt.out_dir + "/result.h5"))
    throw frazil::JobError("--out", "'" + opt.out_dir + "' already holds a run; choose another directory");
  frazil::Checkpoint c = frazil::read_checkpoint(from);
  if (!c.finished)
    throw frazil::JobError("DIR", "the run in '" + parent_dir + "' has not finished; finish it with 'frazil-engine resume " +
                                      parent_dir + "' first");
  nlohmann::json doc = nlohmann::json::parse(c.job_document);
  doc["time"]["duration"] = until;
  const frazil::JobConfig job = frazil::parse_job(doc);
  frazil::check_extension(nlohmann::json::parse(c.job_document), c.snapshot.step, job);
  if (job.total_steps() == c.snapshot.step)
    throw frazil::JobError("--until", "the run already ends at " + std::to_string(until) + " s; give a later time");
  fs::create_directories(opt.out_dir);
  fs::copy_file(from, opt.out_dir + "/checkpoint.h5", fs::copy_options::overwrite_existing);
  return frazil::resume_job(opt, &job) == frazil::RunOutcome::finished ? 0 : kInterrupted;
}

int main(int argc, char** argv) {
  CLI::App app{"Frazil DEM engine: Hertz-Mindlin contacts with COR-consistent damping for granular ice.\n"
               "Exit codes: 0 success, 2 bad input, 3 stopped with a checkpoint (resume later), 1 internal error."};
  app.set_version_flag("--version", std::string(frazil::engine_version()) + " (" + frazil::build_info() + ")");
  app.require_subcommand(1);
  int threads = 0;
  int steps_per_sweep = 0;
  std::string simd = "automatic";
  const std::string simd_help =
      "Instruction-set path of the hot loops: automatic (the widest the CPU has; env FRAZIL_SIMD sets it) | "
      "scalar | avx2 | avx512; results are bitwise the same on every path";
  const std::string sweep_help =
      "Most steps one sweep over the slabs may run (default: 3 on beds larger than the cache, else 1); "
      "results are bitwise the same for any value";

  // run
  auto* run = app.add_subcommand("run", "Run a job file; writes DIR/result.h5, result.xdmf and checkpoint.h5");
  std::string job_path, out_dir;
  std::int64_t stop_at = -1, crash_at = -1;
  bool quiet = false;
  std::string progress_trace;
  run->add_option("JOB", job_path, "Job file (JSON, proto/job.schema.json)")->required();
  run->add_option("--out", out_dir, "Output directory (must not hold a run yet)")->required();
  run->add_option("--threads", threads, "OpenMP threads (default: all cores); results are bitwise the same for any count");
  run->add_option("--stop-at-step", stop_at, "Write a checkpoint at this step and stop, as on SIGTERM (for testing resume)");
  run->add_option("--crash-at-step", crash_at, "Die abruptly at this step, without a checkpoint (for testing crash safety)");
  run->add_option("--steps-per-sweep", steps_per_sweep, sweep_help)->check(CLI::Range(1, frazil::Simulation::kMaxStepsPerSweep));
  run->add_flag("--quiet", quiet, "No progress lines on stderr");
  run->add_option("--progress-trace", progress_trace,
                  "Write what the progress meter was told (each update's step and time, each landing forecast) to this "
                  "file when the run ends: the record the ETA tests replay (docs/engine.md, \"Progress and ETA\")");
  run->add_option("--simd", simd, simd_help)->check(CLI::IsMember({"automatic", "scalar", "avx2", "avx512"}));

  // resume
  auto* resume = app.add_subcommand("resume", "Continue a stopped or crashed run from its last checkpoint");
  resume->add_option("DIR", out_dir, "Run directory")->required();
  resume->add_option("--threads", threads, "OpenMP threads");
  resume->add_option("--stop-at-step", stop_at, "Checkpoint and stop at this step (testing)");
  resume->add_option("--steps-per-sweep", steps_per_sweep, sweep_help)->check(CLI::Range(1, frazil::Simulation::kMaxStepsPerSweep));
  resume->add_flag("--quiet", quiet, "No progress lines on stderr");
  resume->add_option("--simd", simd, simd_help)->check(CLI::IsMember({"automatic", "scalar", "avx2", "avx512"}));

  // validate
  auto* validate = app.add_subcommand("validate", "Check a job file with every check run makes (the particles, overlaps, dt); prints the job with every "
                                   "default filled in");
  validate->add_option("JOB", job_path, "Job file ('-': standard input)")->required();
  bool with_particles = false, batch = false;
  double memory_bytes = 0;
  // The particles are always made and checked now (issue 30); the flag stays for the
  // scripts and the service that pass it.
  validate->add_flag("--particles", with_particles,
                     "Accepted for older scripts: validate always makes and checks the initial particles, as run does "
                     "(domain, overlaps, dt against the stability limit, memory)");
  validate->add_option("--memory-bytes", memory_bytes,
                       "Memory to check the job against (default: this machine's)")->check(CLI::PositiveNumber);
  validate->add_flag("--batch", batch,
                     "JOB holds a JSON array of {job, input}: a job and, for insertion.packing or .from_job, the "
                     "file it names; print one JSON array of verdicts, {ok, job, particles, steps, estimated_bytes, "
                     "cells, restitution} or {ok: false, field, error} (the service's validator)");

  // restitution
  auto* restitution = app.add_subcommand(
      "restitution", "Print a job's restitution profiles and labels, as JSON {pair: {model, label, speeds, e}, wall: ...} "
                     "(wall only where it differs): the restitution.json a run writes");
  restitution->add_option("JOB", job_path, "Job file ('-': standard input)")->required();

  // impact
  auto* impact = app.add_subcommand("impact", "Simulate one normal (or oblique) collision and print one JSON object");
  double v = 1.0, e = 0.5, e_max = 0.89, v_c = 0.5, b = 0.25, vt = 0, radius = 0.015, steps_per_contact = 2000;
  double friction = 0.3;
  std::string model = "constant", damping = "tsuji", rule = "cut", pair = "sphere-sphere", restitution_json;
  bool elastic = false;
  impact->add_option("--v", v, "Normal approach speed, m/s")->check(CLI::PositiveNumber);
  impact->add_option("--e", e, "Restitution (model constant)")->check(CLI::Range(1e-9, 1.0));
  impact->add_option("--model", model, "Restitution model")->check(CLI::IsMember({"constant", "higa"}));
  impact->add_option("--e-max", e_max, "Higa: quasi-elastic restitution")->check(CLI::Range(1e-9, 1.0));
  impact->add_option("--v-c", v_c, "Higa: critical speed, m/s")->check(CLI::PositiveNumber);
  impact->add_option("--restitution", restitution_json,
                     "Any restitution model, as the JSON object of a job's `restitution` (overrides --model, --e, "
                     "--e-max, --v-c)");
  impact->add_option("--damping", damping, "tsuji | kuwabara_kono | dashpot | hunt_crossley | generalised");
  impact->add_option("--b", b, "Overlap exponent for --damping generalised")->check(CLI::Range(0.0, 2.0));
  impact->add_option("--rule", rule, "cut (never pull) | keep")->check(CLI::IsMember({"cut", "keep"}));
  impact->add_option("--pair", pair, "sphere-sphere | sphere-wall")->check(CLI::IsMember({"sphere-sphere", "sphere-wall"}));
  impact->add_option("--tangential-speed", vt, "Oblique impact: tangential contact-point speed, m/s");
  impact->add_option("--friction", friction, "Coulomb mu for oblique impacts")->check(CLI::NonNegativeNumber);
  impact->add_option("--radius", radius, "Sphere radius, m")->check(CLI::PositiveNumber);
  impact->add_option("--steps-per-contact", steps_per_contact, "dt = Hertz contact time / this")->check(CLI::Range(20.0, 1e6));
  impact->add_flag("--elastic", elastic, "No damping at all (Hertz check)");

  // cor-table
  auto* cor = app.add_subcommand("cor-table", "Print the e -> c map the engine uses, as CSV e,c");
  cor->add_option("--damping", damping, "tsuji | kuwabara_kono | dashpot | hunt_crossley | generalised");
  cor->add_option("--b", b, "Overlap exponent for --damping generalised")->check(CLI::Range(0.0, 2.0));
  cor->add_option("--rule", rule, "cut | keep")->check(CLI::IsMember({"cut", "keep"}));

  CLI::App* bench = frazil::apps::add_bench_command(app);
  bench->add_option("--simd", simd, simd_help)->check(CLI::IsMember({"automatic", "scalar", "avx2", "avx512"}));
#ifdef FRAZIL_WITH_ZENOH
  CLI::App* serve = frazil::apps::add_serve_command(app);
#endif

  // continue
  auto* cont = app.add_subcommand("continue", "Continue a finished run to a later end time, in a new directory: bitwise "
                                              "the same as one run to that time (docs/engine.md)");
  std::string parent_dir;
  double until = 0;
  cont->add_option("DIR", parent_dir, "The finished run's directory (its final checkpoint.h5)")->required();
  cont->add_option("--until", until, "New end time, s (time.duration of the continued job)")->required();
  cont->add_option("--out", out_dir, "Output directory of the continuation (must not hold a run yet)")->required();
  cont->add_option("--threads", threads, "OpenMP threads");
  cont->add_option("--stop-at-step", stop_at, "Checkpoint and stop at this step (testing)");
  cont->add_option("--steps-per-sweep", steps_per_sweep, sweep_help)->check(CLI::Range(1, frazil::Simulation::kMaxStepsPerSweep));
  cont->add_flag("--quiet", quiet, "No progress lines on stderr");
  cont->add_option("--simd", simd, simd_help)->check(CLI::IsMember({"automatic", "scalar", "avx2", "avx512"}));

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& err) {
    return app.exit(err) == 0 ? 0 : kBadInput;
  }
  if (threads > 0) omp_set_num_threads(threads);
  frazil::SimdPath simd_path = frazil::SimdPath::automatic;
  try {
    simd_path = frazil::simd_resolve(frazil::parse_simd_path(simd));  // a bad FRAZIL_SIMD is bad input too
  } catch (const std::exception& err) {
    std::cerr << "error: " << err.what() << "\n";
    return kBadInput;
  }

  try {
    if (*run || *resume || *cont) {
      std::signal(SIGTERM, on_signal);
      std::signal(SIGINT, on_signal);
      frazil::RunOptions opt;
      opt.out_dir = out_dir;
      opt.progress = !quiet;
      opt.stop = &stop_requested;
      opt.stop_at_step = stop_at;
      opt.crash_at_step = crash_at;
      opt.steps_per_sweep = steps_per_sweep;
      opt.simd = simd_path;
      opt.progress_trace = progress_trace;
      if (*cont) return continue_run(parent_dir, until, opt);
      const frazil::RunOutcome outcome =
          *run ? frazil::run_job(frazil::parse_job_file(job_path), opt) : frazil::resume_job(opt);
      return outcome == frazil::RunOutcome::finished ? 0 : kInterrupted;
    }
    if (*bench) return frazil::apps::run_bench_command(simd_path);
#ifdef FRAZIL_WITH_ZENOH
    if (*serve) {
      std::signal(SIGTERM, on_signal);
      std::signal(SIGINT, on_signal);
      return frazil::apps::run_serve_command(stop_requested);
    }
#endif
    if (*validate) {
      if (batch) return validate_batch(job_path, memory_bytes);
      const frazil::JobConfig job = job_path == "-" ? frazil::parse_job(read_json(std::cin, "JOB"))
                                                    : frazil::parse_job_file(job_path);
      frazil::prepare_particles(job, memory_bytes);  // every check run makes (issue 30)
      std::cout << job.document.dump(2) << "\n";
      return 0;
    }
    if (*restitution) {
      const frazil::JobConfig job = job_path == "-" ? frazil::parse_job(read_json(std::cin, "JOB"))
                                                    : frazil::parse_job_file(job_path);
      std::cout << frazil::restitution_profiles(job).dump() << "\n";
      return 0;
    }
    if (*impact) {
      // Two bodies: threads would only add overhead.
      if (threads <= 0) omp_set_num_threads(1);
      frazil::ImpactSpec spec;
      spec.speed = v;
      spec.wall = pair == "sphere-wall";
      spec.radius = radius;
      spec.damping_b = parse_damping(damping, b);
      spec.rule = parse_rule(rule);
      spec.elastic = elastic;
      spec.tangential_speed = vt;
      spec.material.friction = friction;
      spec.wall_material = spec.material;
      spec.steps_per_contact = steps_per_contact;
      nlohmann::json given = model == "higa" ? nlohmann::json{{"model", "higa"}, {"e_max", e_max}, {"v_c", v_c}}
                                             : nlohmann::json{{"model", "constant"}, {"e", e}};
      if (!restitution_json.empty()) {
        try {
          given = nlohmann::json::parse(restitution_json);
        } catch (const nlohmann::json::parse_error& err) {
          throw frazil::JobError("--restitution", std::string("not valid JSON: ") + err.what());
        }
      }
      spec.restitution = frazil::parse_restitution(given, "restitution");
      const frazil::ImpactResult r = frazil::run_impact(spec);
      nlohmann::json j = {{"e_target", r.e_target}, {"e_measured", r.e_measured}, {"contact_time", r.contact_time},
                          {"max_overlap", r.max_overlap}, {"peak_force", r.peak_force},
                          {"hertz_contact_time", r.hertz_contact_time}, {"hertz_max_overlap", r.hertz_max_overlap},
                          {"hertz_peak_force", r.hertz_peak_force}, {"energy_error", r.energy_error},
                          {"ledger_residual", r.ledger_residual},
                          {"dt", r.dt}, {"steps", r.steps}, {"v0", v}, {"pair", pair}, {"damping", damping},
                          {"rule", rule}, {"model", spec.restitution.model()}, {"label", spec.restitution.label()}};
      if (vt != 0) j["tangential_ratio"] = r.tangential_ratio;
      std::cout << j.dump() << "\n";
      return 0;
    }
    if (*cor) {
      const frazil::CorTable& table = frazil::CorTable::get(parse_damping(damping, b), parse_rule(rule));
      std::printf("e,c\n");
      for (int k = 1; k <= 999; ++k) {  // e = 0.001 ... 0.999
        const double ek = k / 1000.0;
        std::printf("%.3f,%.10g\n", ek, table.c_for(ek));
      }
      std::printf("1.000,0\n");
      return 0;
    }
  } catch (const frazil::JobError& err) {
    std::fprintf(stderr, "error: %s\n", err.what());
    return kBadInput;
  } catch (const std::exception& err) {
    std::fprintf(stderr, "error: internal: %s\n", err.what());
    return 1;
  }
  return 0;
}
