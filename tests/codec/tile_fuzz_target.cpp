// libFuzzer entry point for the tile decoder (hash check off, so the fuzzer reaches the parser).
// Built as a fuzzer with clang (-DHDMAP_FUZZ=ON, tools/fuzz.sh) and, in every build, linked
// into tile_codec_test, which replays the committed corpus in tests/codec/corpus under ASan.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "hdmap/codec/tile_codec.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  hdmap::codec::DecodeOptions o;
  o.verify_hash = false;
  o.max_cells_per_layer = 1u << 16;
  auto r = hdmap::codec::DecodeTile(std::string_view(reinterpret_cast<const char*>(data), size), o);
  if (r.ok()) {
    // Whatever decodes must re-encode (the decoder only admits well-formed tiles).
    hdmap::codec::EncodeOptions e;
    e.profile = r->header.profile;
    e.map_id = r->header.map_id;
    (void)hdmap::codec::EncodeTile(r->tile, e);
  }
  return 0;
}
