// Helpers shared by the hdmapctl subcommands that talk to hdmapd (upload, jobs, tiles, changes):
// the connection from the global options, regions from flags, and API messages as JSON.
#pragma once

#include <google/protobuf/message.h>

#include <memory>
#include <optional>
#include <string>

#include "cli_common.hpp"
#include "hdmap/client/map_client.hpp"
#include "hdmap/v1/geometry.pb.h"

namespace hdmap::cli {

/// A client for g.server with g.token and TLS (when g.ca_cert is set). Errors: NOT_FOUND (CA file).
Result<std::unique_ptr<client::MapClient>> ConnectService(const GlobalOptions& g);

/// --bbox "min_x,min_y,max_x,max_y" (map frame, m) or --latlon "min_lat,min_lon,max_lat,max_lon"
/// (deg); at most one. Errors: INVALID_ARGUMENT naming the flag.
Result<hdmap::v1::Region> ParseRegion(const std::string& bbox, const std::string& latlon);

/// A message as JSON with the proto field names; enums as their names; 64-bit integers as
/// numbers; bytes fields as their size (`<name>_bytes`), never their content.
nlohmann::json ProtoToJson(const google::protobuf::Message& m);

/// "queued" -> JOB_QUEUED etc. ("" -> unspecified). Errors: INVALID_ARGUMENT.
Result<int> ParseEnumFlag(const std::string& value, const std::string& flag, const google::protobuf::EnumDescriptor* e,
                          const std::string& prefix);

}  // namespace hdmap::cli
