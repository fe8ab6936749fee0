#include "hdmap/server/auth.hpp"

#include <yaml-cpp/yaml.h>
#include "hdmap/digest/sha256.hpp"

#include <cctype>
#include <fstream>
#include <set>
#include <sstream>

namespace hdmap::server {

const char* RoleName(Role role) {
  switch (role) {
    case Role::kVehicle:
      return "vehicle";
    case Role::kEngineer:
      return "engineer";
    case Role::kReader:
      return "reader";
    case Role::kAdmin:
      return "admin";
  }
  return "?";
}

Result<Role> ParseRole(std::string_view name) {
  if (name == "vehicle") return Role::kVehicle;
  if (name == "engineer") return Role::kEngineer;
  if (name == "reader") return Role::kReader;
  if (name == "admin") return Role::kAdmin;
  return Status::InvalidArgument("role '" + std::string(name) + "' is not one of vehicle, engineer, reader, admin");
}

std::string Sha256Hex(std::string_view data) { return digest::Sha256Hex(data); }

namespace {}  // namespace

Result<TokenStore> TokenStore::Parse(std::string_view yaml_text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(std::string(yaml_text));
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(source + ": not valid YAML: " + e.what());
  }
  auto err = [&](const std::string& key, const std::string& what) {
    return Status::InvalidArgument(source + ": " + key + ": " + what);
  };
  if (!root.IsMap()) return err("<top level>", "expected a mapping with the key 'tokens'");
  TokenStore store;
  std::set<std::string> names;
  try {
    bool have_tokens = false;
    for (const auto& kv : root) {
      const std::string key = kv.first.Scalar();
      if (key != "tokens") return err(key, "unknown key (known keys: tokens)");
      if (have_tokens) return err(key, "duplicate key");
      have_tokens = true;
      const YAML::Node& list = kv.second;
      if (!list.IsSequence()) return err("tokens", "expected a list");
      for (size_t i = 0; i < list.size(); ++i) {
        const std::string at = "tokens[" + std::to_string(i) + "]";
        const YAML::Node& e = list[i];
        if (!e.IsMap()) return err(at, "expected a mapping");
        Principal p;
        std::string hash;
        bool have_role = false;
        std::set<std::string> seen;
        for (const auto& f : e) {
          const std::string k = f.first.Scalar();
          const std::string fk = at + "." + k;
          if (!seen.insert(k).second) return err(fk, "duplicate key");
          if (!f.second.IsScalar()) return err(fk, "expected a string");
          const std::string v = f.second.Scalar();
          if (k == "name") {
            p.name = v;
          } else if (k == "role") {
            auto r = ParseRole(v);
            if (!r.ok()) return err(fk, r.status().message());
            p.role = *r;
            have_role = true;
          } else if (k == "vehicle_id") {
            p.vehicle_id = v;
          } else if (k == "sha256") {
            hash = v;
          } else {
            return err(fk, "unknown key (known keys: name, role, vehicle_id, sha256)");
          }
        }
        if (p.name.empty()) return err(at + ".name", "required");
        if (!have_role) return err(at + ".role", "required");
        if (!digest::IsLowerSha256Hex(hash))
          return err(at + ".sha256", "expected 64 lowercase hex digits (hdmapd --hash-token)");
        if (p.role == Role::kVehicle && p.vehicle_id.empty()) {
          return err(at + ".vehicle_id", "required for role vehicle");
        }
        if (p.role != Role::kVehicle && !p.vehicle_id.empty()) {
          return err(at + ".vehicle_id", "only vehicle tokens name a vehicle");
        }
        if (!names.insert(p.name).second) return err(at + ".name", "duplicate token name '" + p.name + "'");
        if (!store.by_hash_.emplace(hash, p).second) return err(at + ".sha256", "the same token is listed twice");
      }
    }
  } catch (const YAML::Exception& e) {
    return Status::InvalidArgument(source + ": " + e.what());
  }
  return store;
}

Result<TokenStore> TokenStore::Load(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": cannot open the tokens file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return Parse(ss.str(), path);
}

Result<Principal> TokenStore::Authenticate(std::string_view token) const {
  const auto it = by_hash_.find(Sha256Hex(token));
  if (it == by_hash_.end())
    return Status(StatusCode::kUnauthenticated, "unknown API token").WithReason("TOKEN_UNKNOWN");
  return it->second;
}

const char* RpcName(Rpc rpc) {
  switch (rpc) {
    case Rpc::kCreateMap:
      return "CreateMap";
    case Rpc::kGetMapInfo:
      return "GetMapInfo";
    case Rpc::kListMaps:
      return "ListMaps";
    case Rpc::kUpdateMapSettings:
      return "UpdateMapSettings";
    case Rpc::kImportBaseMap:
      return "ImportBaseMap";
    case Rpc::kUploadDriveLog:
      return "UploadDriveLog";
    case Rpc::kGetUpload:
      return "GetUpload";
    case Rpc::kGetJob:
      return "GetJob";
    case Rpc::kListJobs:
      return "ListJobs";
    case Rpc::kWatchJob:
      return "WatchJob";
    case Rpc::kCancelJob:
      return "CancelJob";
    case Rpc::kListTiles:
      return "ListTiles";
    case Rpc::kGetTile:
      return "GetTile";
    case Rpc::kFetchUpdatedTiles:
      return "FetchUpdatedTiles";
    case Rpc::kWatchTiles:
      return "WatchTiles";
    case Rpc::kListChangeReports:
      return "ListChangeReports";
    case Rpc::kGetChangeReport:
      return "GetChangeReport";
    case Rpc::kReviewChange:
      return "ReviewChange";
    case Rpc::kRevertJob:
      return "RevertJob";
  }
  return "?";
}

bool RoleAllows(Role role, Rpc rpc) {
  if (role == Role::kAdmin) return true;
  switch (rpc) {
    case Rpc::kCreateMap:
    case Rpc::kUpdateMapSettings:
    case Rpc::kImportBaseMap:
      return false;
    case Rpc::kGetMapInfo:
    case Rpc::kListMaps:
    case Rpc::kListTiles:
    case Rpc::kGetTile:
    case Rpc::kFetchUpdatedTiles:
    case Rpc::kWatchTiles:
      return role == Role::kReader || role == Role::kEngineer;
    case Rpc::kUploadDriveLog:
      return role == Role::kVehicle;
    case Rpc::kGetUpload:
    case Rpc::kGetJob:
    case Rpc::kListJobs:
    case Rpc::kWatchJob:
      return role == Role::kVehicle || role == Role::kEngineer;
    case Rpc::kListChangeReports:
    case Rpc::kGetChangeReport:  // a reader looks at changes (the review page), an engineer decides
      return role == Role::kReader || role == Role::kEngineer;
    case Rpc::kCancelJob:
    case Rpc::kReviewChange:
    case Rpc::kRevertJob:
      return role == Role::kEngineer;
  }
  return false;
}

Status Authorize(const Principal& principal, Rpc rpc) {
  if (RoleAllows(principal.role, rpc)) return Status::Ok();
  return Status(StatusCode::kPermissionDenied, std::string("role ") + RoleName(principal.role) + " (token '" +
                                                   principal.name + "') may not call " + RpcName(rpc))
      .WithReason("ROLE_DENIED");
}

Result<std::string> BearerToken(std::string_view v) {
  const auto unauth = [](const std::string& m) { return Status(StatusCode::kUnauthenticated, m); };
  if (v.empty()) {
    return unauth("missing API token: send the metadata 'authorization: Bearer <token>'").WithReason("TOKEN_MISSING");
  }
  constexpr std::string_view kScheme = "bearer ";
  if (v.size() <= kScheme.size())
    return unauth("malformed authorization metadata: expected 'Bearer <token>'").WithReason("TOKEN_MALFORMED");
  for (size_t i = 0; i < kScheme.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(v[i])) != kScheme[i]) {
      return unauth("malformed authorization metadata: expected 'Bearer <token>'").WithReason("TOKEN_MALFORMED");
    }
  }
  std::string token(v.substr(kScheme.size()));
  while (!token.empty() && token.front() == ' ') token.erase(token.begin());
  while (!token.empty() && (token.back() == ' ' || token.back() == '\r' || token.back() == '\n')) token.pop_back();
  if (token.empty()) return unauth("empty API token");
  return token;
}

}  // namespace hdmap::server
