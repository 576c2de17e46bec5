#pragma once
// `frazil-engine bench`: named throughput cases (docs/performance.md).
#include <CLI/CLI.hpp>

#include "frazil/simd.hpp"

namespace frazil::apps {

// Registers the subcommand; run_bench_command(simd) runs it once the command line is parsed.
CLI::App* add_bench_command(CLI::App& app);
int run_bench_command(SimdPath simd = SimdPath::automatic);

}  // namespace frazil::apps
