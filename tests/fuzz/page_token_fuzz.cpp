#include <cstdlib>
#include <string>
#include <string_view>

#include "fuzz_targets.hpp"
#include "hdmap/v1/jobs.pb.h"
#include "page_token.hpp"  // server/src

namespace hdmap::fuzz {

int PageTokenOneInput(const uint8_t* data, size_t size) {
  const std::string_view token(reinterpret_cast<const char*>(data), size);
  hdmap::v1::ListJobsRequest request;  // the filters a client pages with
  request.set_map_id("city");
  request.set_page_size(50);
  auto fields = server::DecodePageToken(token, "ListJobs", request, 2);
  if (!fields.ok()) {
    if (fields.status().code() != StatusCode::kInvalidArgument) std::abort();
    return 0;
  }
  // A token that decodes carries fields that a fresh token carries the same way.
  const std::string fresh = server::EncodePageToken("ListJobs", request, *fields);
  auto again = server::DecodePageToken(fresh, "ListJobs", request, 2);
  if (!again.ok() || *again != *fields) std::abort();
  // ... and it is refused for other filters or another RPC.
  hdmap::v1::ListJobsRequest other = request;
  other.set_map_id("elsewhere");
  if (server::DecodePageToken(token, "ListJobs", other, 2).ok()) std::abort();
  if (server::DecodePageToken(token, "ListTiles", request, 2).ok()) std::abort();
  return 0;
}

}  // namespace hdmap::fuzz

#ifdef HDMAP_FUZZ_ENTRY
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return hdmap::fuzz::PageTokenOneInput(data, size);
}
#endif
