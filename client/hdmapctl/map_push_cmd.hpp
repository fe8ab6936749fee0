#pragma once

#include <CLI/CLI.hpp>

#include "cli_common.hpp"

namespace hdmap::cli {
/// `hdmapctl map push DIR`: adds the subcommand to the `map` group.
void AddMapPushCommand(CLI::App* map, GlobalOptions& g, int* exit_code);
/// `hdmapctl map list` and `map get MAP`: the server's maps (map_server_cmd.cpp).
void AddMapServerCommands(CLI::App* map, GlobalOptions& g, int* exit_code);
}  // namespace hdmap::cli
