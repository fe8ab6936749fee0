#include <cstdlib>
#include <string>
#include <string_view>

#include "fuzz_targets.hpp"
#include "hdmap/errordetails/error_details.hpp"

namespace hdmap::fuzz {

int ErrorDetailsOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  int code = 0;
  auto d = errordetails::Decode(bytes, &code);
  if (!d) return 0;
  // What decodes re-encodes (on an UNAVAILABLE status) to the same detail, with the encoder's
  // defaults filled in: the code's name as reason, a retry delay.
  const Status again = Status::Unavailable("fuzz").WithDetail(*d);
  auto back = errordetails::Decode(errordetails::Encode(again, 1000));
  if (!back) std::abort();
  ErrorDetail want = *d;
  if (want.reason.empty()) want.reason = "UNAVAILABLE";
  if (want.retry_after_ms <= 0) want.retry_after_ms = 1000;
  if (!(*back == want)) std::abort();
  return 0;
}

}  // namespace hdmap::fuzz

#ifdef HDMAP_FUZZ_ENTRY
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return hdmap::fuzz::ErrorDetailsOneInput(data, size);
}
#endif
