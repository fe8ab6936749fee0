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
  kExitOk = 0,        ///< success
  kExitNegative = 1,  ///< ran, but the outcome is negative (e.g. registration did not converge)
  kExitUsage = 2,     ///< bad flags or values
  kExitInput = 3,     ///< an input file is missing, unreadable or corrupt
  kExitService = 4,   ///< the server is unreachable or refused the request
  kExitInternal = 5,  ///< a bug: please report
};

struct GlobalOptions {
  bool json = false;                       ///< machine-readable output on stdout
  std::string server = "127.0.0.1:50051";  ///< hdmapd address (env HDMAP_SERVER)
  std::string token;                       ///< API token (--token, env HDMAP_TOKEN, config file `token`)
  std::string ca_cert;                     ///< PEM file: use TLS trusting it (--ca-cert, env HDMAP_CA_CERT, `ca_cert`)
  std::string tls_server_name;             ///< expected certificate name (--tls-server-name, `tls_server_name`)
  std::string config_file;                 ///< --config, env HDMAP_CONFIG, default ~/.config/hdmap/hdmapctl.yaml
  double timeout_s = 10.0;                 ///< deadline of each unary call (--timeout, s); DEADLINE_EXCEEDED past it
};

/// Loads the client config file (strict YAML: server, token, ca_cert, tls_server_name) named by
/// --config in argv, env HDMAP_CONFIG or the default path (if it exists), then applies the env
/// vars HDMAP_SERVER, HDMAP_TOKEN, HDMAP_CA_CERT over it; flags (parsed later) override both.
/// Returns false (after printing the error) when a named config file is missing or invalid.
bool LoadConfigAndEnv(int argc, char** argv, GlobalOptions* g);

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
void AddImportCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddMapCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddUploadCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddJobsCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddTilesCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddChangesCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddHealthCommands(CLI::App& app, GlobalOptions& g, int* exit_code);
void AddPipelineCommands(CLI::App& app, GlobalOptions& g, int* exit_code);

}  // namespace hdmap::cli
