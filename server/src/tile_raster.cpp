#include "tile_raster.hpp"

#include <cairo.h>

#include <algorithm>
#include <cmath>

#include "hdmap/core/geometry/voxel_key.hpp"

namespace hdmap::server {
namespace {

struct Rgb {
  double r, g, b;
};

// A perceptually ordered ramp (dark blue -> teal -> green -> yellow), t in [0, 1].
Rgb Ramp(double t) {
  static constexpr Rgb kStops[] = {{0.18, 0.20, 0.53}, {0.13, 0.47, 0.63}, {0.16, 0.69, 0.50}, {0.99, 0.85, 0.20}};
  constexpr int kLast = static_cast<int>(std::size(kStops)) - 1;
  t = std::clamp(t, 0.0, 1.0) * kLast;
  const int i = std::min(static_cast<int>(t), kLast - 1);
  const double f = t - i;
  return {kStops[i].r + f * (kStops[i + 1].r - kStops[i].r), kStops[i].g + f * (kStops[i + 1].g - kStops[i].g),
          kStops[i].b + f * (kStops[i + 1].b - kStops[i].b)};
}

cairo_status_t AppendPng(void* closure, const unsigned char* data, unsigned int length) {
  static_cast<std::string*>(closure)->append(reinterpret_cast<const char*>(data), length);
  return CAIRO_STATUS_SUCCESS;
}

}  // namespace

Result<std::string> RenderTileRasterPng(const core::Tile& tile, const RasterOptions& o) {
  if (o.size_px < 16 || o.size_px > 2048) return Status::InvalidArgument("raster size must be in [16, 2048] px");
  if (!(o.z_high > o.z_low)) return Status::InvalidArgument("raster z_high must exceed z_low");
  const core::TileConfig& cfg = tile.config();
  cairo_surface_t* surf = cairo_image_surface_create(CAIRO_FORMAT_ARGB32, o.size_px, o.size_px);
  cairo_t* cr = cairo_create(surf);
  cairo_set_antialias(cr, CAIRO_ANTIALIAS_NONE);
  if (tile.num_layers() > 0) {
    size_t finest = 0;
    for (size_t l = 1; l < tile.num_layers(); ++l) {
      if (cfg.ndt_resolutions[l] < cfg.ndt_resolutions[finest]) finest = l;
    }
    const double res = cfg.ndt_resolutions[finest];
    const double scale = o.size_px / cfg.tile_size;  // px per metre
    const double x0 = tile.key().ix * cfg.tile_size, y1 = (tile.key().iy + 1) * cfg.tile_size;
    // Cells of one x/y column: the highest mean wins (a top-down view), opacity by the column's points.
    struct Column {
      double z = -INFINITY;
      uint64_t points = 0;
    };
    std::map<std::pair<int64_t, int64_t>, Column> columns;
    for (const auto& kc : tile.SortedCells(finest)) {
      if (kc.stats.count == 0) continue;
      const double z = core::VoxelCentre(kc.key, res).z() + kc.stats.Mean().z();
      Column& c = columns[{kc.key.x(), kc.key.y()}];
      c.z = std::max(c.z, z);
      c.points += kc.stats.count;
    }
    for (const auto& [xy, c] : columns) {
      const Rgb rgb = Ramp((c.z - o.z_low) / (o.z_high - o.z_low));
      const double alpha = std::min(1.0, 0.35 + 0.15 * std::log2(1.0 + static_cast<double>(c.points)));
      cairo_set_source_rgba(cr, rgb.r, rgb.g, rgb.b, alpha);
      const double px = (xy.first * res - x0) * scale, py = (y1 - (xy.second + 1) * res) * scale;
      cairo_rectangle(cr, std::floor(px), std::floor(py), std::ceil(res * scale), std::ceil(res * scale));
      cairo_fill(cr);
    }
  }
  cairo_destroy(cr);
  cairo_surface_flush(surf);
  std::string png;
  const cairo_status_t st = cairo_surface_write_to_png_stream(surf, AppendPng, &png);
  cairo_surface_destroy(surf);
  if (st != CAIRO_STATUS_SUCCESS)
    return Status::Internal(std::string("PNG encoding failed: ") + cairo_status_to_string(st));
  return png;
}

}  // namespace hdmap::server
