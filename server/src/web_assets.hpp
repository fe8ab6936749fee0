// The review page's static files, built into hdmapd (server/web/, and Leaflet from Debian's
// libjs-leaflet at build time) by server/web/embed_assets.cmake: no install path to get wrong,
// no CDN.
#pragma once

#include <cstddef>
#include <string_view>

namespace hdmap::server {

struct WebAsset {
  std::string_view name;  ///< file name, served under /static/ (index.html also at /)
  std::string_view content_type;
  std::string_view body;
};

extern const WebAsset kWebAssets[];
extern const size_t kNumWebAssets;

}  // namespace hdmap::server
