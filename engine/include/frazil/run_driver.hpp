#pragma once
// Runs a job to completion: diagnostics, snapshots and checkpoints on their triggers,
// progress with ETA, a clean stop (checkpoint, then return) when asked.
#include <atomic>
#include <functional>
#include <string>

#include "frazil/job.hpp"
#include "frazil/progress_meter.hpp"
#include "frazil/simulation.hpp"

namespace frazil {

enum class RunOutcome { finished, interrupted };

struct RunOptions {
  std::string out_dir;
  bool progress = true;                       // progress lines with ETA on stderr
  const std::atomic<bool>* stop = nullptr;    // checked after every advance (up to 64 steps): checkpoint and return
  std::int64_t stop_at_step = -1;             // for tests: behave as if stopped at this step
  std::int64_t crash_at_step = -1;            // for tests: die abruptly (no checkpoint) at this step
  // Observers, for transports built on top (the Zenoh publisher): called on their triggers.
  std::function<void(const Simulation&, const Diagnostics&)> on_diagnostics;
  // Called after every advance (the steps up to the next observed one, at most 64, run
  // by Simulation::run); always at the steps that are multiples of on_step_every (1: every
  // step, so one step per sweep).
  std::function<void(const Simulation&, const ProgressMeter&)> on_step;
  std::int64_t on_step_every = 1;
  // Engine options of this run (SimConfig's; they change speed only, never the bits).
  int steps_per_sweep = 0;                    // 0: automatic
  SimdPath simd = SimdPath::automatic;        // automatic: FRAZIL_SIMD, else the widest path
  // Called after each file of the run is in place, with its name relative to out_dir:
  // every snapshot, every checkpoint, the final one included (what a continuation or a
  // branch starts from), then result.h5 and result.xdmf. (The worker offers them over the
  // fabric.)
  std::function<void(const std::string& name)> on_file;
  // Who runs it, for the result's provenance (io/provenance.hpp): the worker's engine id;
  // empty on the command line.
  std::string worker_id;
  // Where to write what the progress meter was told (progress_trace.hpp) when the run
  // ends; empty: nowhere.
  std::string progress_trace;
};

// Fresh run into out_dir (which must not hold a run yet). Throws JobError on bad input.
RunOutcome run_job(const JobConfig& job, const RunOptions& options);
// Continues the run in out_dir from its checkpoint. With `extension`, a finished run is
// continued to that job's end (a continuation, docs/engine.md "Continuing a finished run"):
// its filled document must equal the checkpoint's but for time.duration, which may only
// grow, and name. The result is bitwise that of one run to the new end (series, impact
// statistics, final state) when the old end was a diagnostics step. Throws JobError.
RunOutcome resume_job(const RunOptions& options, const JobConfig* extension = nullptr);

// Throws JobError unless `extension` continues the run whose filled document is `parent`
// (as resume_job requires) from step `parent_step`.
void check_extension(const nlohmann::json& parent, std::int64_t parent_step, const JobConfig& extension);

}  // namespace frazil
