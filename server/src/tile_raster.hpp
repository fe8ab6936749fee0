// A top-down raster of one map tile for the review page: each cell of the tile's finest NDT
// layer is a square coloured by the height of its mean (a fixed ramp over [z_low, z_high], so
// neighbouring tiles match) with opacity growing with its point count; empty space is
// transparent. North (+y) is up. Deterministic: the same tile gives the same PNG bytes.
#pragma once

#include <string>

#include "hdmap/core/status.hpp"
#include "hdmap/core/tile/tile.hpp"

namespace hdmap::server {

struct RasterOptions {
  int size_px = 256;     ///< width and height, [16, 2048]
  double z_low = -3.0;   ///< height (m, map frame) at the cold end of the ramp
  double z_high = 12.0;  ///< height at the warm end
};

/// The PNG bytes. Errors: INVALID_ARGUMENT (options), INTERNAL (the PNG encoder failed).
Result<std::string> RenderTileRasterPng(const core::Tile& tile, const RasterOptions& options = {});

}  // namespace hdmap::server
