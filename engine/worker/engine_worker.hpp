#pragma once
// `frazil-engine serve`: a long-running worker that takes jobs over Zenoh, runs them with
// the engine core and streams their frames, statistics and status (proto/keys.md, "The
// engine worker"). The core knows nothing of this layer: it sees a RunOptions with a stop
// flag and two observers.
#include <atomic>
#include <string>

namespace frazil::worker {

struct WorkerOptions {
  std::string zenoh_config;     // JSON5 text of a Zenoh configuration
  std::string data_dir;         // jobs run in data_dir/jobs/{job_id}/
  std::string engine_id;        // unique while in use; default hostname-pid
  int threads = 0;              // OpenMP threads per job (0: all cores)
  double frame_interval = 0.01; // s of simulated time between frames
  double poll_interval = 1.0;   // s between work requests while idle
  bool once = false;            // exit after the first job (for tests and batch use)
};

// Serves until `stop` is set (SIGTERM/SIGINT). A running job is then checkpointed, given
// back with status Queued ("interrupted: ..."), and serve returns 0.
int serve(const WorkerOptions& options, const std::atomic<bool>& stop);

std::string default_engine_id();

}  // namespace frazil::worker
