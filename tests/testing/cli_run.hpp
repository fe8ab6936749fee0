// Running the real hdmapctl binary from a test: exit code, stdout and stderr.
#pragma once

#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>

namespace hdmap::testing {

struct CliRun {
  int exit_code;
  std::string out, err;
};

/// Runs a shell command line whose stderr is redirected to `err_path` by the caller's `cmd`.
inline CliRun RunCommand(const std::string& cmd, const std::string& err_path) {
  CliRun r{-1, "", ""};
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) r.out.append(buf.data(), n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream e(err_path);
  r.err.assign(std::istreambuf_iterator<char>(e), {});
  return r;
}

/// Runs `<build>/client/hdmapctl ARGS` through the shell (ARGS is not escaped: quote paths with
/// spaces yourself); stderr goes through `dir`/stderr.txt.
inline CliRun Hdmapctl(const std::string& args, const std::string& dir) {
  const std::string err_path = dir + "/stderr.txt";
  return RunCommand(std::string(HDMAP_BINARY_DIR) + "/client/hdmapctl " + args + " 2>" + err_path, err_path);
}

}  // namespace hdmap::testing
