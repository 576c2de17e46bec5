#include "serve_command.hpp"

#include <fstream>
#include <sstream>

#include "engine_worker.hpp"
#include "frazil/job.hpp"

namespace frazil::apps {

namespace {
std::string config_path;
worker::WorkerOptions options;
}  // namespace

CLI::App* add_serve_command(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "serve", "Run as a long-running worker: take jobs over Zenoh, stream frames, statistics and status "
               "(proto/keys.md)");
  cmd->add_option("--zenoh", config_path, "Zenoh configuration file (JSON5), e.g. a peer connecting to the service")
      ->required()
      ->check(CLI::ExistingFile);
  cmd->add_option("--data", options.data_dir, "Data directory; jobs run in DIR/jobs/{job_id}/")->required();
  cmd->add_option("--engine-id", options.engine_id, "Engine id (default: hostname-pid)");
  cmd->add_option("--threads", options.threads, "OpenMP threads per job (default: all cores)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--frame-interval", options.frame_interval, "Simulated seconds between published frames")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--poll-interval", options.poll_interval, "Seconds between work requests while idle")
      ->check(CLI::Range(0.01, 3600.0))
      ->capture_default_str();
  cmd->add_flag("--once", options.once, "Exit after the first job");
  return cmd;
}

int run_serve_command(const std::atomic<bool>& stop) {
  std::ifstream in(config_path);
  std::stringstream text;
  text << in.rdbuf();
  if (!in) throw JobError("--zenoh", "cannot read '" + config_path + "'");
  options.zenoh_config = text.str();
  return worker::serve(options, stop);
}

}  // namespace frazil::apps
