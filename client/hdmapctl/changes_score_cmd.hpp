#pragma once

#include <CLI/CLI.hpp>

#include "cli_common.hpp"

namespace hdmap::cli {
/// `hdmapctl changes score`: adds the subcommand to the `changes` group.
void AddChangesScoreCommand(CLI::App* changes, GlobalOptions& g, int* exit_code);
}  // namespace hdmap::cli
