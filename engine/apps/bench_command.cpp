#include "bench_command.hpp"

#include <cstdio>

namespace frazil::apps {

CLI::App* add_bench_command(CLI::App& app) {
  return app.add_subcommand("bench", "Run the named throughput cases and print their figures");
}

int run_bench_command() {
  std::fprintf(stderr, "error: bench: no cases yet\n");
  return 1;
}

}  // namespace frazil::apps
