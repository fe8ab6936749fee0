// Page tokens and page sizes of the List RPCs (AIP-158).
//
// A token is opaque to clients: "p1." and the hex of "<rpc>;<request hash>;<cursor fields>"
// (fields separated by ';'). The request hash covers the request with its paging fields
// (page_token, page_size, limit) cleared, so a token replayed with other filters is
// INVALID_ARGUMENT instead of a silently wrong page. The cursor fields are the keyset of the last
// item the previous page returned (and, for tiles, the pinned map version), never an offset, so
// pages stay consistent while jobs commit. Decoding is defensive: bounded length, hex only, the
// RPC and the field count checked; a field is never interpreted here (the caller parses it).
#pragma once

#include <google/protobuf/message.h>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "hdmap/core/status.hpp"

namespace hdmap::server {

/// The token for the page after the one whose last item has keyset `cursor`.
std::string EncodePageToken(std::string_view rpc, const google::protobuf::Message& request,
                            const std::vector<std::string>& cursor);

/// The cursor fields of `token` (exactly `fields` of them), checked against the RPC and the
/// request it is used with. Errors: INVALID_ARGUMENT ("page_token: ...") for a token that does not
/// decode, belongs to another RPC, or came with different filters.
Result<std::vector<std::string>> DecodePageToken(std::string_view token, std::string_view rpc,
                                                 const google::protobuf::Message& request, size_t fields);

/// The number of items a page returns: `page_size`, else the legacy `limit`, else
/// `default_size`; coerced to at most `max_size` (AIP-158: a larger page_size is not an error).
uint32_t PageSize(uint32_t page_size, uint32_t legacy_limit, uint32_t default_size, uint32_t max_size);

/// The (time, id) cursor of a token ("" = the first page: nullopt). Errors: as DecodePageToken.
Result<std::optional<std::pair<int64_t, std::string>>> DecodeTimeIdCursor(std::string_view token, std::string_view rpc,
                                                                          const google::protobuf::Message& request);

/// A page fetched with one item more than `page` (that tells whether another page follows): cuts
/// it to `page` items and, when it was longer, calls `next(last kept item)` to set the token.
template <class T, class Next>
void EndPage(std::vector<T>* items, uint32_t page, const Next& next) {
  if (items->size() <= page) return;
  items->resize(page);
  next(items->back());
}

/// A cursor field parsed as a signed or unsigned 64-bit decimal. Errors: INVALID_ARGUMENT.
Result<int64_t> ParseCursorInt(const std::string& field);
Result<uint64_t> ParseCursorUInt(const std::string& field);

}  // namespace hdmap::server
