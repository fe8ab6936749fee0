// hdmap-bench: benchmarks measured side by side with their baselines in one run, reported as
// ratios (docs/benchmarks.md). One subcommand per area; each prints a table, or JSON with --json.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <string>
#include <vector>

#include "bench_common.hpp"

namespace hdmap::bench {

// `hdmap-bench NAME ARGS...` runs the sibling executable hdmap-bench-NAME with ARGS (benchmarks
// that link the workers and the simulator but not PCL).
void AddDispatch(CLI::App& app, const std::string& name, const std::string& what) {
  auto* cmd = app.add_subcommand(name, what);
  cmd->allow_extras();
  cmd->set_help_flag();  // --help goes to the executable
  cmd->callback([cmd, name] {
    const std::string exe = SelfDir() + "hdmap-bench-" + name;
    std::vector<std::string> args = {exe};
    for (const auto& a : cmd->remaining()) args.push_back(a);
    std::vector<char*> av;
    for (auto& a : args) av.push_back(a.data());
    av.push_back(nullptr);
    ::execv(exe.c_str(), av.data());
    std::perror(("hdmap-bench: cannot run " + exe).c_str());
    g_exit_code = 5;
  });
}

void AddPipelineBench(CLI::App& app) {
  AddDispatch(app, "pipeline", "worker pipeline on the simulator scenario suite (runs hdmap-bench-pipeline)");
}

}  // namespace hdmap::bench

int main(int argc, char** argv) {
  hdmap::bench::g_argv0 = argv[0];
  CLI::App app{"hdmap-bench: benchmarks against their baselines"};
  app.require_subcommand(1);
  hdmap::bench::AddNdtBench(app);
  hdmap::bench::AddLogioBench(app);
  hdmap::bench::AddCodecBench(app);
  hdmap::bench::AddLayoutBench(app);
  hdmap::bench::AddServiceBench(app);
  hdmap::bench::AddStoreBench(app);
  hdmap::bench::AddPipelineBench(app);
  hdmap::bench::AddDispatch(
      app, "workers", "jobs per hour with 1 and 2 hdmap-worker processes on one queue (runs hdmap-bench-workers)");
  CLI11_PARSE(app, argc, argv);
  return hdmap::bench::g_exit_code;
}
