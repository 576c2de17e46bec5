#pragma once
// `frazil-engine bench`: named throughput cases (docs/performance.md).
#include <CLI/CLI.hpp>

namespace frazil::apps {

// Registers the subcommand; run_bench_command() runs it once the command line is parsed.
CLI::App* add_bench_command(CLI::App& app);
int run_bench_command();

}  // namespace frazil::apps
