/// @file auth.hpp
/// @brief API tokens and roles. Tokens are stored only as SHA-256 hashes in a YAML file
/// (auth.tokens_file); a call presents the token as `authorization: Bearer <token>`.
///
/// Tokens file (strict: unknown keys, duplicate names or hashes, bad roles fail start-up):
/// @code
///   tokens:
///     - name: veh-7-uploader          # shown in logs and as the reviewer of a change
///       role: vehicle                 # vehicle | engineer | reader | admin
///       vehicle_id: veh-7             # vehicle tokens only: the vehicle it may upload for
///       sha256: 5e884898da28047151d0e56f8dc6292773603d0d6aabbdd62a11ef721d1542d8
/// @endcode
/// `hdmapd --hash-token` prints the hash of a token read from stdin.
///
/// Roles (docs/api.md has the per-RPC matrix): vehicle uploads its own logs and sees its own
/// uploads and jobs; reader reads map info and tiles; engineer additionally sees all jobs and
/// uploads, cancels jobs and reads and reviews change reports; admin may do everything,
/// including creating maps, changing their settings and importing base maps.
/// Thread-safe: a TokenStore is immutable after Load.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>

#include "hdmap/core/status.hpp"

namespace hdmap::server {

enum class Role { kVehicle = 0, kEngineer = 1, kReader = 2, kAdmin = 3 };
const char* RoleName(Role role);
Result<Role> ParseRole(std::string_view name);

/// Who is calling.
struct Principal {
  std::string name;  ///< token name
  Role role = Role::kReader;
  std::string vehicle_id;  ///< vehicle tokens only
};

/// Lowercase hex SHA-256 of `data` (OpenSSL).
std::string Sha256Hex(std::string_view data);

class TokenStore {
 public:
  /// Parses a tokens file's text. Errors: INVALID_ARGUMENT naming the entry and key.
  static Result<TokenStore> Parse(std::string_view yaml_text, const std::string& source = "<tokens>");
  /// Reads a tokens file. Errors: NOT_FOUND, INVALID_ARGUMENT.
  static Result<TokenStore> Load(const std::string& path);

  /// The principal of a bearer token. Errors: UNAUTHENTICATED (unknown token).
  Result<Principal> Authenticate(std::string_view token) const;
  size_t size() const { return by_hash_.size(); }

 private:
  std::unordered_map<std::string, Principal> by_hash_;  // hex SHA-256 -> principal
};

/// The RPCs of hdmap.v1.MapService that need a token (GetServerInfo needs none).
enum class Rpc {
  kCreateMap,
  kGetMapInfo,
  kListMaps,
  kUpdateMapSettings,
  kImportBaseMap,
  kUploadDriveLog,
  kGetUpload,
  kGetJob,
  kListJobs,
  kWatchJob,
  kCancelJob,
  kListTiles,
  kGetTile,
  kFetchUpdatedTiles,
  kWatchTiles,
  kListChangeReports,
  kGetChangeReport,
  kReviewChange,
  kRevertJob,
};
inline constexpr int kNumRpcs = 19;
const char* RpcName(Rpc rpc);
/// Whether `role` may call `rpc` at all (ownership checks, e.g. a vehicle's own jobs, come on
/// top in the handlers).
bool RoleAllows(Role role, Rpc rpc);
/// OK or PERMISSION_DENIED naming the role and the RPC.
Status Authorize(const Principal& principal, Rpc rpc);

/// Extracts the token of an `authorization` metadata value ("Bearer <token>", case-insensitive
/// scheme). Errors: UNAUTHENTICATED (missing, empty, or another scheme).
Result<std::string> BearerToken(std::string_view authorization_value);

}  // namespace hdmap::server
