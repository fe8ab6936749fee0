// hdmap-bench: benchmarks measured side by side with their baselines in one run, reported as
// ratios (docs/benchmarks.md). One subcommand per area; each prints a table, or JSON with --json.
#include <CLI/CLI.hpp>

#include "bench_common.hpp"

int main(int argc, char** argv) {
  CLI::App app{"hdmap-bench: benchmarks against their baselines"};
  app.require_subcommand(1);
  hdmap::bench::AddNdtBench(app);
  hdmap::bench::AddLogioBench(app);
  hdmap::bench::AddCodecBench(app);
  hdmap::bench::AddLayoutBench(app);
  hdmap::bench::AddServiceBench(app);
  CLI11_PARSE(app, argc, argv);
  return hdmap::bench::g_exit_code;
}
