/// @file map_client.hpp
/// @brief C++ client of hdmapd (hdmap.v1.MapService, docs/api.md). gRPC types stay inside;
/// callers get hdmap::Result values holding the API's protobuf messages (hdmap/v1/*.pb.h), or
/// plain structs for the few client-side computations (upload progress, tile sync).
///
/// @code
///   ClientConfig cc;
///   cc.token = std::getenv("HDMAP_TOKEN");
///   auto client = hdmap::client::MapClient::Connect("127.0.0.1:50051", cc);
///   HDMAP_ASSIGN_OR_RETURN(auto info, client->GetServerInfo());
///   HDMAP_ASSIGN_OR_RETURN(UploadResult up, client->UploadLog("/data/drive_0001.hdlog"));
///   std::cout << up.job_id;
/// @endcode
/// Errors are the server's codes as sent (docs/api.md); DEADLINE_EXCEEDED when the call ran out of
/// its deadline (ClientConfig::deadline_ms, stream_deadline_s).
/// Thread-safe: one MapClient may be used from several threads (each call has its own context).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hdmap/core/status.hpp"
#include "hdmap/v1/changes.pb.h"
#include "hdmap/v1/jobs.pb.h"
#include "hdmap/v1/maps.pb.h"
#include "hdmap/v1/tiles.pb.h"
#include "hdmap/v1/uploads.pb.h"

namespace hdmap::client {

struct ClientConfig {
  int deadline_ms = 10000;            ///< per unary RPC (streams: stream_deadline_s)
  int64_t stream_deadline_s = 86400;  ///< upper bound of one streaming call
  std::string token;                  ///< API token, sent as `authorization: Bearer <token>` ("" = none)
  /// TLS: when true the channel uses TLS, trusting `ca_cert_pem` (PEM text; empty = the system roots).
  bool tls = false;
  std::string ca_cert_pem;
  std::string tls_server_name;               ///< expected certificate name if it differs from the host
  uint64_t max_message_bytes = 64ull << 20;  ///< largest message received (tiles)
};

struct ServerInfo {
  std::string version;
  int64_t start_time_ns = 0;
  std::vector<std::string> features;
};

/// Upload progress, reported after every acknowledged chunk.
struct UploadProgress {
  std::string upload_id;
  uint64_t total_bytes = 0;
  uint64_t acked_bytes = 0;   ///< durable on the server
  uint64_t resumed_from = 0;  ///< offset the current attempt started at
  double mb_per_s = 0.0;      ///< over the current attempt (MB = 10^6 bytes)
  double eta_s = 0.0;
  uint32_t reconnects = 0;  ///< dropped connections recovered so far
};

struct UploadOptions {
  uint64_t chunk_bytes = 4ull << 20;    ///< bytes per UploadChunk (<= the server's limits.max_chunk_bytes)
  uint64_t window_bytes = 32ull << 20;  ///< unacknowledged bytes in flight
  int max_attempts = 20;                ///< connection attempts in total (1 = no automatic resume)
  int initial_backoff_ms = 100;         ///< doubles per failed attempt, at most 5 s
  std::function<void(const UploadProgress&)> on_progress;
};

struct UploadResult {
  std::string upload_id;
  std::string job_id;
  std::string log_id;
  bool duplicate = false;   ///< the server already had this log; job_id is its job
  uint64_t bytes = 0;       ///< file size
  uint64_t bytes_sent = 0;  ///< chunk bytes sent over all attempts (retries included)
  uint32_t reconnects = 0;
  double seconds = 0.0;
  double mb_per_s = 0.0;  ///< file bytes / seconds, hashing excluded
};

/// What a drive-log file says about itself (read from its header chunk) and its SHA-256.
struct LogFileInfo {
  std::string log_id, vehicle_id, map_id;
  uint64_t size_bytes = 0;
  std::string sha256_hex;
};
/// Reads the header chunk (format of docs/formats.md "Drive logs") and hashes the whole file.
/// Errors: NOT_FOUND, DATA_LOSS / INVALID_ARGUMENT (not a drive log).
Result<LogFileInfo> InspectLogFile(const std::string& path);

class MapClient {
 public:
  /// Creates a channel to `address` (host:port). Connection happens lazily on the first call.
  static std::unique_ptr<MapClient> Connect(const std::string& address, const ClientConfig& config = {});
  ~MapClient();
  const ClientConfig& config() const;

  /// Errors: UNAVAILABLE (no server), DEADLINE_EXCEEDED (no answer within the deadline), others as sent.
  Result<ServerInfo> GetServerInfo();
  /// grpc.health.v1.Health/Check of `service` ("" = the server as a whole): "SERVING",
  /// "NOT_SERVING", ... Needs no token. Errors: UNAVAILABLE, NOT_FOUND (unknown service).
  Result<std::string> CheckHealth(const std::string& service = "");

  // ---- maps
  Result<hdmap::v1::MapInfo> CreateMap(const hdmap::v1::CreateMapRequest& request);
  Result<hdmap::v1::MapInfo> GetMapInfo(const std::string& map_id);
  /// Every map, sorted by id (pages through ListMaps).
  Result<std::vector<hdmap::v1::MapInfo>> ListMaps();
  /// Writes the fields of `settings` named in `update_mask` ("review_policy", "confirmations_k",
  /// "*"); with an empty mask, the non-zero fields.
  Result<hdmap::v1::MapInfo> UpdateMapSettings(const std::string& map_id, const hdmap::v1::MapSettings& settings,
                                               const std::vector<std::string>& update_mask = {});
  /// Streams tiles: `next` fills one ImportTile and returns true, or returns false at the end.
  Result<hdmap::v1::ImportBaseMapResponse> ImportBaseMap(
      const std::string& map_id, const std::string& import_id, bool replace,
      const std::function<Result<bool>(hdmap::v1::ImportTile*)>& next);
  /// Exact-profile tile blobs (the key is read from each blob's header).
  Result<hdmap::v1::ImportBaseMapResponse> ImportBaseMap(const std::string& map_id, const std::string& import_id,
                                                         bool replace, const std::vector<std::string>& exact_blobs);

  // ---- uploads
  /// Uploads a drive log with automatic resume: after a dropped connection it reconnects (with
  /// backoff) and continues from the server's durable offset. Non-retryable errors
  /// (INVALID_ARGUMENT, PERMISSION_DENIED, UNAUTHENTICATED, DATA_LOSS, ...) end it at once.
  Result<UploadResult> UploadLog(const std::string& path, const UploadOptions& options = {});
  Result<hdmap::v1::UploadInfo> GetUpload(const std::string& upload_id);

  // ---- jobs
  Result<hdmap::v1::Job> GetJob(const std::string& job_id);
  /// The List calls page through the listing transparently (AIP-158: one call per page of
  /// `page_size`, the server's default when 0): `limit` caps the total (0 = everything), and a
  /// `page_token` starts from that page.
  Result<std::vector<hdmap::v1::Job>> ListJobs(const hdmap::v1::ListJobsRequest& request);
  /// Calls `on_event` for every event until the job ends (OK) or `on_event` returns false (OK).
  Status WatchJob(const std::string& job_id, const std::function<bool(const hdmap::v1::Job&)>& on_event);
  Result<hdmap::v1::Job> CancelJob(const std::string& job_id);
  /// Enqueues the revert of an applied job; returns the revert job.
  Result<hdmap::v1::Job> RevertJob(const std::string& map_id, const std::string& job_id);

  // ---- tiles
  /// Pages like ListJobs; all pages describe the map version of the first. `truncated` and
  /// `next_page_token` say that more tiles follow the cap.
  Result<hdmap::v1::ListTilesResponse> ListTiles(const hdmap::v1::ListTilesRequest& request);
  Result<hdmap::v1::GetTileResponse> GetTile(const hdmap::v1::GetTileRequest& request);
  /// Streams the newer tiles and deletions to `on_update` (an error from it cancels the call);
  /// returns the map version watermark of the final message.
  Result<uint64_t> FetchUpdatedTiles(const hdmap::v1::FetchUpdatedTilesRequest& request,
                                     const std::function<Status(hdmap::v1::TileUpdate&)>& on_update);
  /// Calls `on_event` per tile event until it returns false (then OK) or the stream fails.
  Status WatchTiles(const hdmap::v1::WatchTilesRequest& request,
                    const std::function<bool(const hdmap::v1::TileEvent&)>& on_event);

  // ---- change reports
  /// Pages like ListJobs.
  Result<std::vector<hdmap::v1::ChangeRegion>> ListChangeReports(const hdmap::v1::ListChangeReportsRequest& request);
  Result<hdmap::v1::GetChangeReportResponse> GetChangeReport(const hdmap::v1::GetChangeReportRequest& request);
  Result<hdmap::v1::ReviewChangeResponse> ReviewChange(const hdmap::v1::ReviewChangeRequest& request);

 private:
  MapClient() = default;
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace hdmap::client
