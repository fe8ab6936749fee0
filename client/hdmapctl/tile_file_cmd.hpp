// hdmapctl tiles inspect|export: local tile blob files (storage/codec), no server involved.
#pragma once

#include <CLI/CLI.hpp>

#include "cli_common.hpp"

namespace hdmap::cli {

/// Adds `inspect` and `export` to the `tiles` group (called by AddTilesCommands).
void AddTileFileCommands(CLI::App* tiles, GlobalOptions& g, int* exit_code);

}  // namespace hdmap::cli
