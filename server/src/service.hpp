// Internals of the hdmap.v1.MapService implementation, shared by map_service.cpp (unary
// handlers, server start-up), upload_reactor.cpp and stream_reactors.cpp.
//
// Threading: gRPC callback reactions only authenticate, validate and hand the work to the
// Executor; storage calls (SQLite, fsync'd appends, blob reads) and codec work run there.
// Streaming reactors keep one operation in flight at a time (read, task, write or a scheduled
// poll), so each is touched by one thread at a time; their Finish is called exactly once.
#pragma once

#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/spdlog.h>

#include <atomic>
#include <cctype>
#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>

#include "blob_cache.hpp"
#include "executor.hpp"
#include "hdmap/server/auth.hpp"
#include "hdmap/server/config.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/storage/log/log_validation.hpp"
#include "hdmap/storage/stores.hpp"
#include "hdmap/v1/map_service.grpc.pb.h"
#include "metrics.hpp"
#include "projection.hpp"

namespace hdmap::server {

int64_t NowNs();

/// One RPC as the access log sees it.
struct CallLog {
  std::string rpc;
  std::string request_id;
  std::string peer;
  std::string principal = "-";
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  std::string detail;  ///< extra key=value pairs for the log line
};

/// A streaming reactor that the shutdown path must be able to end.
class StoppableStream {
 public:
  virtual ~StoppableStream() = default;
  /// Called once on shutdown (under the registry lock): end the stream soon with UNAVAILABLE.
  virtual void StopNow() = 0;
};

/// In-memory state of an open upload shared by the streams that resume it: the newest stream
/// (`gen`) owns it; `checkpoint` is the validator state at the last chunk boundary.
struct UploadSlot {
  std::mutex mu;
  uint64_t gen = 0;                  // Guarded by mu
  std::string checkpoint;            // Guarded by mu
  uint64_t checkpoint_boundary = 0;  // Guarded by mu
  uint64_t persisted_boundary = 0;   // Guarded by mu
};

/// A map's immutable parts (tile layout, projection), cached after the first lookup.
struct MapStatic {
  core::TileConfig tile_config;
  core::ProjectorInfo projector;
};

struct ServiceContext {
  ServerConfig config;
  std::optional<storage::Stores> stores;
  std::optional<TokenStore> tokens;
  std::unique_ptr<Executor> executor;
  std::unique_ptr<BlobCache> blobs;  ///< tile blobs served (null when server.tile_cache_bytes is 0)
  mutable RpcMetrics metrics;        ///< what /metrics reports (thread-safe)
  std::shared_ptr<spdlog::logger> log;
  std::atomic<bool> stopping{false};
  int64_t start_ns = 0;
  storage::FrameLimits frame_limits;

  std::mutex streams_mu;
  std::set<StoppableStream*> streams;  // Guarded by streams_mu

  std::mutex uploads_mu;
  std::map<std::string, std::shared_ptr<UploadSlot>> upload_slots;  // Guarded by uploads_mu
  std::mutex enqueue_mu;  ///< serializes "committed upload -> job" so a log gets exactly one job

  std::mutex maps_mu;
  std::map<std::string, MapStatic> map_static;  // Guarded by maps_mu

  /// A watcher's next look at the store: run once, by its poll timer or by a store change
  /// (storage::ChangeFeed), whichever comes first.
  struct PendingLook {
    std::atomic<bool> ran{false};
    std::function<void()> fn;
    void Run() {
      if (!ran.exchange(true)) std::exchange(fn, nullptr)();
    }
  };
  /// Schedules `fn` after watch.poll_interval_ms, or at the next store change if sooner.
  /// False when the server is stopping (nothing scheduled).
  bool LookAgain(std::function<void()> fn);
  /// Runs every pending look now (on the executor): the ChangeFeed's callback.
  void WakeWatchers();
  std::mutex looks_mu;
  std::vector<std::shared_ptr<PendingLook>> looks;  // Guarded by looks_mu
  uint64_t feed_subscription = 0;
  /// The gRPC health service (set once the server listens): ProbeStore flips it.
  grpc::HealthCheckServiceInterface* health = nullptr;
  std::mutex health_mu;       // orders the probe's flips against shutdown's NOT_SERVING
  bool store_healthy = true;  // Guarded by health_mu
  /// Reads the store once (the queue's counts); on a change of outcome sets the health service
  /// NOT_SERVING / SERVING (both "" and hdmap.v1.MapService) and logs event=store_unavailable /
  /// store_available. Never after shutdown began.
  void ProbeStore();

  // --- helpers used by every handler ---
  /// Request id, peer, and the x-request-id initial metadata.
  CallLog StartCall(grpc::CallbackServerContext* ctx, const char* rpc) const;
  /// Token -> principal -> role check. Errors: UNAUTHENTICATED, PERMISSION_DENIED.
  Result<Principal> Authenticate(const grpc::CallbackServerContext* ctx, Rpc rpc) const;
  /// FAILED_PRECONDITION when the server has no store.
  Status RequireStore() const;
  /// One access-log line; returns the grpc status for `s`.
  grpc::Status LogFinish(const CallLog& call, const Status& s) const;

  /// The map (NOT_FOUND naming `field`) and its cached static parts.
  Result<storage::MapInfo> GetMap(const std::string& map_id, const std::string& field) const;
  Result<MapStatic> GetMapStatic(const std::string& map_id, const std::string& field);
  /// A tile version's blob in a profile (1 exact, 2 compact), through the blob cache.
  Result<std::shared_ptr<const std::string>> TileBlob(const std::string& map_id, core::TileKey key, uint64_t version,
                                                      int profile);
  /// A storage MapInfo as the API message (projection parsed from projector_yaml).
  Result<hdmap::v1::MapInfo> MapToProto(const storage::MapInfo& m) const;

  void RegisterStream(StoppableStream* s);
  void UnregisterStream(StoppableStream* s);
  void StopStreams();

  // --- uploads (upload_reactor.cpp) ---
  std::shared_ptr<UploadSlot> Slot(const std::string& upload_id);
  void DropSlot(const std::string& upload_id);
  /// A committed upload's job: enqueues it if the commit happened but the job was not recorded
  /// yet (a crash in between). Returns the job id.
  Result<std::string> EnsureJob(const std::string& upload_id);
  /// The job of an already committed log (duplicate detection), "" if none is recorded.
  std::string FindJobOfLog(const storage::UploadRequest& r) const;
  /// Expires abandoned uploads and drops their slots and checkpoints (runs periodically).
  void SweepUploads();
  /// The /metrics page: the RPC counters plus what a scrape samples from the store (queue depth,
  /// oldest queued job, map versions; hdmap_store_up 0 when the store cannot be read) and the
  /// tile cache.
  std::string RenderMetrics() const;
  /// Deletes orphan tile blobs (storage.orphan_blob_grace_s) when storage.blob_sweep_interval_s
  /// has passed since the last sweep, or now with `force`; logs one line with the counts.
  void SweepBlobs(bool force);
  std::atomic<int64_t> last_blob_sweep_ns{0};
};

/// `r`, its NOT_FOUND naming the resource (`type` "map", "job", "region", ..., id `name`) in the
/// error's detail: ResourceInfo and the reason "<TYPE>_NOT_FOUND" on the wire.
template <typename T>
Result<T> Named(Result<T> r, std::string_view type, const std::string& name) {
  if (r.ok() || r.status().code() != StatusCode::kNotFound) return r;
  std::string reason(type);
  for (char& c : reason) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  return r.status().WithResource(std::string(type), name).WithReason(reason + "_NOT_FOUND");
}

// --- field validation: INVALID_ARGUMENT naming the field ---
/// [A-Za-z0-9_.-]{1,64} (map ids, import ids).
Status ValidateName(const std::string& v, const std::string& field);
/// 1..256 bytes, printable ASCII, no '/' or '\\', not starting with '.' (log, vehicle, job ids).
Status ValidateId(const std::string& v, const std::string& field);
Status ValidateFinite(double v, const std::string& field);
/// 0 (unset) or within [limits.min_timestamp_ns, limits.max_timestamp_ns].
Status ValidateTimestamp(int64_t ns, const std::string& field, const LimitsConfig& limits);
/// Tile key in a sane range (|ix|, |iy| < 2^30).
Status ValidateTileKey(const hdmap::v1::TileKey& k, const std::string& field);

/// Does tile `k` (edge `tile_size`) overlap the x/y box?
bool TileOverlaps(core::TileKey k, double tile_size, const MapBoxD& box);

// --- reactor factories (defined in upload_reactor.cpp / stream_reactors.cpp) ---
grpc::ServerBidiReactor<hdmap::v1::UploadDriveLogRequest, hdmap::v1::UploadDriveLogResponse>* NewUploadReactor(
    ServiceContext* ctx, grpc::CallbackServerContext* call);
grpc::ServerReadReactor<hdmap::v1::ImportBaseMapRequest>* NewImportReactor(ServiceContext* ctx,
                                                                           grpc::CallbackServerContext* call,
                                                                           hdmap::v1::ImportBaseMapResponse* resp);
grpc::ServerWriteReactor<hdmap::v1::JobEvent>* NewWatchJobReactor(ServiceContext* ctx,
                                                                  grpc::CallbackServerContext* call,
                                                                  const hdmap::v1::WatchJobRequest* req);
grpc::ServerWriteReactor<hdmap::v1::TileUpdate>* NewFetchTilesReactor(ServiceContext* ctx,
                                                                      grpc::CallbackServerContext* call,
                                                                      const hdmap::v1::FetchUpdatedTilesRequest* req);
grpc::ServerWriteReactor<hdmap::v1::TileEvent>* NewWatchTilesReactor(ServiceContext* ctx,
                                                                     grpc::CallbackServerContext* call,
                                                                     const hdmap::v1::WatchTilesRequest* req);

}  // namespace hdmap::server
