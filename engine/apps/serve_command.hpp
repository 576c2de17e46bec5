#pragma once
// `frazil-engine serve`: the Zenoh worker (engine/worker/engine_worker.hpp).
#include <atomic>

#include <CLI/CLI.hpp>

namespace frazil::apps {

CLI::App* add_serve_command(CLI::App& app);
int run_serve_command(const std::atomic<bool>& stop);

}  // namespace frazil::apps
