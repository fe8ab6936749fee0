// Shared pieces of the hdmapctl subcommands: global options, exit codes (docs/cli.md), output.
#pragma once

#include <cstdio>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "hdmap/core/status.hpp"

namespace hdmap::cli {

/// Exit codes, the same for every subcommand (docs/cli.md).
enum ExitCode : int {
  kExitOk = 0,          ///< success
  kExitNegative = 1,    ///< ran, but the outcome is negative (e.g. registration did not converge)
  kExitUsage = 2,       ///< bad flags or values
  kExitInput = 3,       ///< an input file is missing, unreadable or corrupt
  kExitService = 4,     ///< the server is unreachable or refused the request
  kExitInternal = 5,    ///< a bug: please report
};

struct GlobalOptions {
  bool json = false;                          ///< machine-readable output on stdout
  std::string server = "127.0.0.1:50051";     ///< hdmapd address (env HDMAP_SERVER)
};

/// Maps a Status to an exit code and prints it on stderr ("hdmapctl: CODE: message").
int Fail(const Status& s);
/// Usage error with a message.
int UsageError(const std::string& message);
/// Prints one JSON object on stdout (one line).
void PrintJson(const nlohmann::json& j);

// Subcommand groups: each adds its subcommands to `app`; the callback sets `*exit_code`.
void AddServerCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddRegisterCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddSimCommands(CLI::App& app, GlobalOptions& g, int* exit_code);

}  // namespace hdmap::cli
