// Shared helpers of the hdmap-bench subcommands.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace hdmap::bench {

inline int g_exit_code = 0;
/// argv[0] of hdmap-bench: sibling executables (hdmap-bench-pipeline, ../../client/hdmapctl) are
/// found relative to it.
inline std::string g_argv0;

/// The directory of argv[0], with a trailing slash (empty when argv[0] has none).
inline std::string SelfDir() {
  const size_t slash = g_argv0.rfind('/');
  return slash == std::string::npos ? std::string() : g_argv0.substr(0, slash + 1);
}

inline double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

template <typename F>
double TimeMs(F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

/// <temp dir>/<name>-<pid>, created now and removed with everything in it on destruction.
class ScratchDir {
 public:
  explicit ScratchDir(const std::string& name)
      : path_(std::filesystem::temp_directory_path() / (name + "-" + std::to_string(::getpid()))) {
    std::filesystem::create_directories(path_);
  }
  ~ScratchDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// A throw-away server started by one of the project's scripts; stopped on destruction.
class ScriptServer {
 public:
  ScriptServer(const std::string& script, const std::string& dir, const std::string& env = "")
      : script_(script), dir_(dir) {
    ok_ = std::system((env + " '" + script_ + "' start '" + dir_ + "' >/dev/null").c_str()) == 0;
  }
  ~ScriptServer() { (void)std::system(("'" + script_ + "' stop '" + dir_ + "' >/dev/null 2>&1").c_str()); }
  bool ok() const { return ok_; }
  std::string File(const std::string& name) const {
    std::ifstream f(dir_ + "/" + name);
    std::string line;
    std::getline(f, line);
    return line;
  }

 private:
  std::string script_, dir_;
  bool ok_ = false;
};

void AddNdtBench(CLI::App& app);
void AddLogioBench(CLI::App& app);
void AddCodecBench(CLI::App& app);
void AddLayoutBench(CLI::App& app);
void AddServiceBench(CLI::App& app);
void AddStoreBench(CLI::App& app);
/// `hdmap-bench pipeline ARGS...`: runs the sibling executable hdmap-bench-pipeline with ARGS.
void AddPipelineBench(CLI::App& app);
/// `hdmap-bench NAME ARGS...`: runs the sibling executable hdmap-bench-NAME with ARGS.
void AddDispatch(CLI::App& app, const std::string& name, const std::string& what);
/// The options of hdmap-bench-pipeline (pipeline_bench.cpp).
void AddPipelineOptions(CLI::App* cmd);

}  // namespace hdmap::bench
