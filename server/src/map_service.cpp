#include "hdmap/server/map_service.hpp"

#include <fcntl.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <spdlog/sinks/stdout_sinks.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "convert.hpp"
#include "hdmap/errordetails/error_details.hpp"
#include "hdmap/storage/projector_yaml.hpp"
#include "hdmap/version.hpp"
#include "hdmap/workers/worker.hpp"
#include "page_token.hpp"
#include "projection.hpp"
#include "service.hpp"
#include "web_server.hpp"

namespace hdmap::server {

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

grpc::Status ToGrpcStatus(const Status& s) {
  if (s.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(static_cast<int>(s.code())), s.message(), errordetails::Encode(s));
}

Status InferField(const google::protobuf::Descriptor* request, Status s) {
  if (!request || (s.code() != StatusCode::kInvalidArgument && s.code() != StatusCode::kOutOfRange)) return s;
  if (s.detail() && !s.detail()->field.empty()) return s;
  const std::string& m = s.message();
  size_t end = 0;
  while (end < m.size() && (std::isalnum(static_cast<unsigned char>(m[end])) || m[end] == '_' || m[end] == '.' ||
                            m[end] == '[' || m[end] == ']')) {
    ++end;
  }
  if (end == 0 || end >= m.size() || (m[end] != ':' && m[end] != ' ')) return s;
  const std::string path = m.substr(0, end);
  const std::string first = path.substr(0, path.find_first_of(".["));
  if (!request->FindFieldByName(first)) return s;  // a sentence, not a field path
  return s.WithField(path);
}

// ------------------------------------------------------------------------------ validation

Status ValidateName(const std::string& v, const std::string& field) {
  if (v.empty()) return Status::InvalidArgument(field + " is empty");
  if (v.size() > 64) return Status::InvalidArgument(field + " has " + std::to_string(v.size()) + " bytes (max 64)");
  for (char c : v) {
    const bool ok =
        (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' || c == '-';
    if (!ok) return Status::InvalidArgument(field + " '" + v + "' may only contain [A-Za-z0-9_.-]");
  }
  return Status::Ok();
}

Status ValidateId(const std::string& v, const std::string& field) {
  if (v.empty()) return Status::InvalidArgument(field + " is empty");
  if (v.size() > 256) return Status::InvalidArgument(field + " has " + std::to_string(v.size()) + " bytes (max 256)");
  if (v[0] == '.') return Status::InvalidArgument(field + " may not start with '.'");
  for (unsigned char c : v) {
    if (c < 0x21 || c > 0x7e || c == '/' || c == '\\') {
      return Status::InvalidArgument(field + " may only contain printable ASCII without spaces, '/' or '\\'");
    }
  }
  return Status::Ok();
}

Status ValidateFinite(double v, const std::string& field) {
  if (!std::isfinite(v)) return Status::InvalidArgument(field + " is not finite");
  return Status::Ok();
}

Status ValidateTimestamp(int64_t ns, const std::string& field, const LimitsConfig& l) {
  if (ns == 0) return Status::Ok();
  if (ns < l.min_timestamp_ns || ns > l.max_timestamp_ns) {
    return Status::InvalidArgument(field + " is " + std::to_string(ns) + " ns, outside [" +
                                   std::to_string(l.min_timestamp_ns) + ", " + std::to_string(l.max_timestamp_ns) +
                                   "] (ns since the Unix epoch, UTC)");
  }
  return Status::Ok();
}

Status ValidateTileKey(const hdmap::v1::TileKey& k, const std::string& field) {
  constexpr int32_t kMax = 1 << 30;
  if (k.ix() <= -kMax || k.ix() >= kMax) return Status::InvalidArgument(field + ".ix is out of range");
  if (k.iy() <= -kMax || k.iy() >= kMax) return Status::InvalidArgument(field + ".iy is out of range");
  return Status::Ok();
}

bool TileOverlaps(core::TileKey k, double s, const MapBoxD& b) {
  const double x0 = k.ix * s, y0 = k.iy * s;
  return x0 <= b.max_x && x0 + s > b.min_x && y0 <= b.max_y && y0 + s > b.min_y;
}

// -------------------------------------------------------------------------- ServiceContext

namespace {

std::string RandomId() {
  static thread_local std::mt19937_64 rng(
      std::random_device{}() ^ static_cast<uint64_t>(std::hash<std::thread::id>()(std::this_thread::get_id())));
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(rng()));
  return buf;
}

std::string Metadata(const grpc::CallbackServerContext* ctx, const char* key) {
  const auto& md = ctx->client_metadata();
  const auto it = md.find(key);
  if (it == md.end()) return {};
  return std::string(it->second.data(), it->second.size());
}

}  // namespace

CallLog ServiceContext::StartCall(grpc::CallbackServerContext* ctx, const char* rpc) const {
  CallLog c;
  c.rpc = rpc;
  std::string id = Metadata(ctx, "x-request-id");
  bool ok = !id.empty() && id.size() <= 64;
  for (char ch : id) {
    ok = ok && ((ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') || ch == '-' ||
                ch == '_' || ch == '.');
  }
  c.request_id = ok ? id : RandomId();
  c.peer = ctx->peer();
  // The review page's HTTP adapter calls in process (no network peer) and names its own client;
  // a network caller cannot pass for one.
  if (c.peer.rfind("ipv4:", 0) != 0 && c.peer.rfind("ipv6:", 0) != 0 && c.peer.rfind("unix:", 0) != 0) {
    const std::string http_peer = Metadata(ctx, "x-hdmap-http-peer");
    if (!http_peer.empty() && http_peer.size() <= 64) c.peer = "http:" + http_peer;
  }
  ctx->AddInitialMetadata("x-request-id", c.request_id);
  return c;
}

Result<Principal> ServiceContext::Authenticate(const grpc::CallbackServerContext* ctx, Rpc rpc) const {
  Principal p;
  if (!config.auth.enabled) {
    p.name = "anonymous";
    p.role = Role::kAdmin;
    return p;
  }
  if (!tokens) return Status(StatusCode::kUnauthenticated, "this server has no API tokens configured");
  HDMAP_ASSIGN_OR_RETURN(std::string token, BearerToken(Metadata(ctx, "authorization")));
  HDMAP_ASSIGN_OR_RETURN(p, tokens->Authenticate(token));
  HDMAP_RETURN_IF_ERROR(Authorize(p, rpc));
  return p;
}

Status ServiceContext::RequireStore() const {
  if (!stores) return Status::FailedPrecondition("this server has no storage configured (storage.root)");
  return Status::Ok();
}

grpc::Status ServiceContext::LogFinish(const CallLog& call, const Status& s) const {
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - call.t0).count();
  metrics.ObserveRpc(call.rpc, s.code(), ms / 1000.0);
  const auto level = s.ok()                                                                     ? spdlog::level::info
                     : (s.code() == StatusCode::kInternal || s.code() == StatusCode::kDataLoss) ? spdlog::level::err
                                                                                                : spdlog::level::warn;
  if (log->should_log(level)) {
    std::string msg = s.ok() ? "" : s.message();
    for (char& ch : msg) {
      if (ch == '"') ch = '\'';
      if (ch == '\n') ch = ' ';
    }
    log->log(level, "rpc={} request_id={} principal={} peer={} code={} ms={:.2f}{}{}{}", call.rpc, call.request_id,
             call.principal, call.peer, StatusCodeName(s.code()), ms, call.detail.empty() ? "" : " ", call.detail,
             s.ok() ? "" : " error=\"" + msg + "\"");
  }
  static const google::protobuf::ServiceDescriptor* service =
      google::protobuf::DescriptorPool::generated_pool()->FindServiceByName("hdmap.v1.MapService");
  const google::protobuf::MethodDescriptor* method = service ? service->FindMethodByName(call.rpc) : nullptr;
  return ToGrpcStatus(InferField(method ? method->input_type() : nullptr, s));
}

void ServiceContext::ProbeStore() {
  if (!stores || !health) return;
  const Status s = stores->jobs->Stats().status();
  const bool ok = s.ok();
  std::lock_guard<std::mutex> lock(health_mu);
  if (ok == store_healthy || stopping.load()) return;
  store_healthy = ok;
  health->SetServingStatus(ok);
  health->SetServingStatus("hdmap.v1.MapService", ok);
  if (ok) {
    log->info("event=store_available health=SERVING");
  } else {
    log->error("event=store_unavailable health=NOT_SERVING error=\"{}\"", s.message());
  }
}

std::string ServiceContext::RenderMetrics() const {
  std::vector<GaugeFamily> g;
  g.push_back({"hdmap_build_info", "The running hdmapd's version (value 1).", "gauge", {{{{"version", kVersion}}, 1}}});
  g.push_back({"hdmap_start_time_seconds", "When this hdmapd started (Unix time).", "gauge", {{{}, start_ns / 1e9}}});
  bool store_up = stores.has_value();
  if (stores) {
    auto q = stores->jobs->Stats();
    store_up = store_up && q.ok();
    if (q.ok()) {
      g.push_back({"hdmap_jobs",
                   "Jobs in the queue, by state.",
                   "gauge",
                   {{{{"state", "queued"}}, static_cast<double>(q->queued)},
                    {{{"state", "running"}}, static_cast<double>(q->running)}}});
      const double age = q->oldest_queued_created_ns == 0 ? 0.0 : (NowNs() - q->oldest_queued_created_ns) / 1e9;
      g.push_back({"hdmap_jobs_oldest_queued_age_seconds",
                   "Age of the oldest queued job (0 when none is queued).",
                   "gauge",
                   {{{}, std::max(0.0, age)}}});
    }
    auto maps = stores->tiles->ListMaps();
    store_up = store_up && maps.ok();
    if (maps.ok()) {
      GaugeFamily v{"hdmap_map_version", "The latest map version (commits so far), by map.", "gauge", {}};
      for (const auto& m : *maps) v.samples.push_back({{{"map", m.map_id}}, static_cast<double>(m.map_version)});
      g.push_back(std::move(v));
    }
  }
  g.push_back({"hdmap_store_up",
               "1 when the last scrape could read the store, else 0.",
               "gauge",
               {{{}, store_up ? 1.0 : 0.0}}});
  if (blobs) {
    g.push_back({"hdmap_tile_cache_hits_total",
                 "Tile blobs served from the cache.",
                 "counter",
                 {{{}, static_cast<double>(blobs->hits())}}});
    g.push_back({"hdmap_tile_cache_misses_total",
                 "Tile blob lookups the cache missed.",
                 "counter",
                 {{{}, static_cast<double>(blobs->misses())}}});
    g.push_back({"hdmap_tile_cache_bytes",
                 "Bytes of tile blobs held by the cache.",
                 "gauge",
                 {{{}, static_cast<double>(blobs->bytes())}}});
  }
  return metrics.Render(g);
}

Result<storage::MapInfo> ServiceContext::GetMap(const std::string& map_id, const std::string& field) const {
  HDMAP_RETURN_IF_ERROR(ValidateName(map_id, field));
  auto m = stores->tiles->GetMap(map_id);
  if (!m.ok() && m.status().code() == StatusCode::kNotFound) {
    return Status::NotFound(field + ": no map '" + map_id + "'")
        .WithReason("MAP_NOT_FOUND")
        .WithResource("map", map_id)
        .WithField(field);
  }
  return m;
}

Result<MapStatic> ServiceContext::GetMapStatic(const std::string& map_id, const std::string& field) {
  {
    std::lock_guard<std::mutex> lock(maps_mu);
    auto it = map_static.find(map_id);
    if (it != map_static.end()) return it->second;
  }
  HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, GetMap(map_id, field));
  auto proj = storage::ParseProjectorInfoYaml(m.projector_yaml);
  if (!proj.ok()) return Status::DataLoss("map '" + map_id + "': stored projection: " + proj.status().message());
  MapStatic st{m.tile_config, *proj};
  std::lock_guard<std::mutex> lock(maps_mu);
  map_static.emplace(map_id, st);
  return st;
}

Result<std::shared_ptr<const std::string>> ServiceContext::TileBlob(const std::string& map_id, core::TileKey key,
                                                                    uint64_t version, int profile) {
  const std::string k = BlobCache::Key(map_id, key.ix, key.iy, version, profile);
  if (blobs) {
    if (auto hit = blobs->Get(k)) return hit;
  }
  HDMAP_ASSIGN_OR_RETURN(std::string blob, stores->tiles->ReadTileBlob(map_id, key, version, profile));
  auto shared = std::make_shared<const std::string>(std::move(blob));
  if (blobs) blobs->Put(k, shared);
  return shared;
}

Result<hdmap::v1::MapInfo> ServiceContext::MapToProto(const storage::MapInfo& m) const {
  hdmap::v1::MapInfo p = ToProtoNoProjection(m);
  auto proj = storage::ParseProjectorInfoYaml(m.projector_yaml);
  if (!proj.ok()) return Status::DataLoss("map '" + m.map_id + "': stored projection: " + proj.status().message());
  *p.mutable_projection() = ProjectionToProto(*proj);
  return p;
}

void ServiceContext::RegisterStream(StoppableStream* s) {
  std::lock_guard<std::mutex> lock(streams_mu);
  streams.insert(s);
  if (stopping.load()) s->StopNow();
}

void ServiceContext::UnregisterStream(StoppableStream* s) {
  std::lock_guard<std::mutex> lock(streams_mu);
  streams.erase(s);
}

void ServiceContext::StopStreams() {
  std::lock_guard<std::mutex> lock(streams_mu);
  for (auto* s : streams) s->StopNow();
}

// ------------------------------------------------------------------------------- service

namespace {

using namespace hdmap::v1;

Result<core::TileConfig> TileConfigFromProto(const TileLayout& t) {
  core::TileConfig c;
  HDMAP_RETURN_IF_ERROR(ValidateFinite(t.tile_size_m(), "tile_layout.tile_size_m"));
  HDMAP_RETURN_IF_ERROR(ValidateFinite(t.evidence_resolution_m(), "tile_layout.evidence_resolution_m"));
  if (t.tile_size_m() != 0) c.tile_size = t.tile_size_m();
  if (t.evidence_resolution_m() != 0) c.evidence_resolution = t.evidence_resolution_m();
  if (c.tile_size <= 0 || c.tile_size > 4096) {
    return Status::InvalidArgument("tile_layout.tile_size_m must be in (0, 4096] m");
  }
  if (t.ndt_resolutions_m_size() > 8)
    return Status::InvalidArgument("tile_layout.ndt_resolutions_m has more than 8 layers");
  if (t.ndt_resolutions_m_size() > 0) {
    c.ndt_resolutions.clear();
    for (int i = 0; i < t.ndt_resolutions_m_size(); ++i) {
      const double r = t.ndt_resolutions_m(i);
      const std::string f = "tile_layout.ndt_resolutions_m[" + std::to_string(i) + "]";
      HDMAP_RETURN_IF_ERROR(ValidateFinite(r, f));
      if (r < 0.05) return Status::InvalidArgument(f + " must be >= 0.05 m");
      c.ndt_resolutions.push_back(r);
    }
  }
  if (c.evidence_resolution < 0.05)
    return Status::InvalidArgument("tile_layout.evidence_resolution_m must be >= 0.05 m");
  Status s = c.Validate();
  if (!s.ok()) return Status::InvalidArgument("tile_layout: " + s.message());
  return c;
}

class MapServiceImpl final : public MapService::CallbackService {
 public:
  explicit MapServiceImpl(ServiceContext* ctx) : c_(ctx) {}

  grpc::ServerUnaryReactor* GetServerInfo(grpc::CallbackServerContext* ctx, const GetServerInfoRequest*,
                                          GetServerInfoResponse* resp) override {
    auto* reactor = ctx->DefaultReactor();
    CallLog call = c_->StartCall(ctx, "GetServerInfo");
    resp->set_version(hdmap::kVersion);
    resp->set_start_time_ns(c_->start_ns);
    resp->add_features("ndt");
    if (c_->stores) {
      for (const char* f : {"maps", "uploads", "jobs", "tiles", "changes"}) resp->add_features(f);
    }
    if (!c_->config.tls.cert_file.empty()) resp->add_features("tls");
    if (c_->config.auth.enabled) resp->add_features("auth");
    reactor->Finish(c_->LogFinish(call, Status::Ok()));
    return reactor;
  }

  // ---------------------------------------------------------------------------------- maps

  grpc::ServerUnaryReactor* CreateMap(grpc::CallbackServerContext* ctx, const CreateMapRequest* req,
                                      CreateMapResponse* resp) override {
    return Unary(ctx, Rpc::kCreateMap, [this, req, resp](const Principal&) -> Status {
      HDMAP_RETURN_IF_ERROR(ValidateName(req->map_id(), "map_id"));
      HDMAP_ASSIGN_OR_RETURN(core::ProjectorInfo proj, ProjectionFromProto(req->projection(), "projection"));
      HDMAP_ASSIGN_OR_RETURN(core::TileConfig tiles, TileConfigFromProto(req->tile_layout()));
      storage::MapInfo m;
      m.map_id = req->map_id();
      m.projector_yaml = storage::ProjectorInfoToYaml(proj);
      m.tile_config = tiles;
      HDMAP_RETURN_IF_ERROR(Settings(req->settings(), &m.review_policy, &m.confirmations_k));
      m.created_ns = NowNs();
      HDMAP_RETURN_IF_ERROR(c_->stores->tiles->CreateMap(m));
      HDMAP_ASSIGN_OR_RETURN(storage::MapInfo stored, c_->GetMap(m.map_id, "map_id"));
      HDMAP_ASSIGN_OR_RETURN(*resp->mutable_map(), c_->MapToProto(stored));
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* GetMapInfo(grpc::CallbackServerContext* ctx, const GetMapInfoRequest* req,
                                       GetMapInfoResponse* resp) override {
    return Unary(ctx, Rpc::kGetMapInfo, [this, req, resp](const Principal&) -> Status {
      HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, c_->GetMap(req->map_id(), "map_id"));
      HDMAP_ASSIGN_OR_RETURN(*resp->mutable_map(), c_->MapToProto(m));
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* ctx, const ListMapsRequest* req,
                                     ListMapsResponse* resp) override {
    return Unary(ctx, Rpc::kListMaps, [this, req, resp](const Principal&) -> Status {
      HDMAP_RETURN_IF_ERROR(c_->RequireStore());
      const uint32_t page = PageSize(req->page_size(), 0, 100, 1000);
      std::string after;
      if (!req->page_token().empty()) {
        HDMAP_ASSIGN_OR_RETURN(auto cursor, DecodePageToken(req->page_token(), "ListMaps", *req, 1));
        after = cursor[0];
      }
      HDMAP_ASSIGN_OR_RETURN(std::vector<storage::MapInfo> maps, c_->stores->tiles->ListMaps());
      std::sort(maps.begin(), maps.end(),
                [](const storage::MapInfo& a, const storage::MapInfo& b) { return a.map_id < b.map_id; });
      std::vector<storage::MapInfo> out;
      for (auto& m : maps) {
        if (!after.empty() && m.map_id <= after) continue;
        out.push_back(std::move(m));
        if (out.size() > page) break;
      }
      EndPage(&out, page, [&](const storage::MapInfo& m) {
        resp->set_next_page_token(EncodePageToken("ListMaps", *req, {m.map_id}));
      });
      for (const auto& m : out) {
        HDMAP_ASSIGN_OR_RETURN(*resp->add_maps(), c_->MapToProto(m));
      }
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* UpdateMapSettings(grpc::CallbackServerContext* ctx, const UpdateMapSettingsRequest* req,
                                              UpdateMapSettingsResponse* resp) override {
    return Unary(ctx, Rpc::kUpdateMapSettings, [this, req, resp](const Principal&) -> Status {
      HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, c_->GetMap(req->map_id(), "map_id"));
      storage::ReviewPolicy policy = m.review_policy;
      uint32_t k = m.confirmations_k;
      if (req->has_update_mask() && req->update_mask().paths_size() > 0) {
        bool write_policy = false, write_k = false;
        for (const std::string& path : req->update_mask().paths()) {
          if (path == "*") {
            write_policy = write_k = true;
          } else if (path == "review_policy") {
            write_policy = true;
          } else if (path == "confirmations_k") {
            write_k = true;
          } else {
            return Status::InvalidArgument("update_mask.paths: '" + path +
                                           "' is not a MapSettings field (review_policy, confirmations_k, *)")
                .WithField("update_mask.paths");
          }
        }
        MapSettings masked;
        if (write_policy) {
          if (req->settings().review_policy() == REVIEW_POLICY_UNSPECIFIED) {
            return Status::InvalidArgument("settings.review_policy: required by update_mask");
          }
          masked.set_review_policy(req->settings().review_policy());
        }
        if (write_k) {
          if (req->settings().confirmations_k() == 0) {
            return Status::InvalidArgument("settings.confirmations_k must be in [1, 1000] (update_mask names it)");
          }
          masked.set_confirmations_k(req->settings().confirmations_k());
        }
        HDMAP_RETURN_IF_ERROR(Settings(masked, &policy, &k, /*update=*/true));
      } else if (req->settings().review_policy() != REVIEW_POLICY_UNSPECIFIED ||
                 req->settings().confirmations_k() != 0) {
        HDMAP_RETURN_IF_ERROR(Settings(req->settings(), &policy, &k, /*update=*/true));
      }
      HDMAP_RETURN_IF_ERROR(c_->stores->tiles->UpdateMapSettings(m.map_id, policy, k));
      HDMAP_ASSIGN_OR_RETURN(storage::MapInfo stored, c_->GetMap(m.map_id, "map_id"));
      HDMAP_ASSIGN_OR_RETURN(*resp->mutable_map(), c_->MapToProto(stored));
      return Status::Ok();
    });
  }

  grpc::ServerReadReactor<ImportBaseMapRequest>* ImportBaseMap(grpc::CallbackServerContext* ctx,
                                                               ImportBaseMapResponse* resp) override {
    return NewImportReactor(c_, ctx, resp);
  }

  // ------------------------------------------------------------------------------- uploads

  grpc::ServerBidiReactor<UploadDriveLogRequest, UploadDriveLogResponse>* UploadDriveLog(
      grpc::CallbackServerContext* ctx) override {
    return NewUploadReactor(c_, ctx);
  }

  grpc::ServerUnaryReactor* GetUpload(grpc::CallbackServerContext* ctx, const GetUploadRequest* req,
                                      GetUploadResponse* resp) override {
    return Unary(ctx, Rpc::kGetUpload, [this, req, resp](const Principal& p) -> Status {
      HDMAP_RETURN_IF_ERROR(ValidateId(req->upload_id(), "upload_id"));
      HDMAP_ASSIGN_OR_RETURN(storage::UploadInfo u,
                             Named(c_->stores->logs->GetUpload(req->upload_id()), "upload", req->upload_id()));
      if (p.role == Role::kVehicle && u.request.vehicle_id != p.vehicle_id) {
        return Status(StatusCode::kPermissionDenied, "upload " + u.upload_id + " belongs to another vehicle")
            .WithReason("OTHER_VEHICLE")
            .WithResource("upload", u.upload_id);
      }
      *resp->mutable_upload() = ToProto(u);
      return Status::Ok();
    });
  }

  // ---------------------------------------------------------------------------------- jobs

  grpc::ServerUnaryReactor* GetJob(grpc::CallbackServerContext* ctx, const GetJobRequest* req,
                                   GetJobResponse* resp) override {
    return Unary(ctx, Rpc::kGetJob, [this, req, resp](const Principal& p) -> Status {
      HDMAP_ASSIGN_OR_RETURN(storage::Job j, LoadJob(req->job_id(), p));
      *resp->mutable_job() = ToProtoNoResult(j);
      return ParseJobResult(j, resp->mutable_job());
    });
  }

  grpc::ServerUnaryReactor* ListJobs(grpc::CallbackServerContext* ctx, const ListJobsRequest* req,
                                     ListJobsResponse* resp) override {
    return Unary(ctx, Rpc::kListJobs, [this, req, resp](const Principal& p) -> Status {
      storage::JobFilter f;
      if (!req->map_id().empty()) {
        HDMAP_RETURN_IF_ERROR(ValidateName(req->map_id(), "map_id"));
        f.map_id = req->map_id();
      }
      if (!req->vehicle_id().empty()) {
        HDMAP_RETURN_IF_ERROR(ValidateId(req->vehicle_id(), "vehicle_id"));
        f.vehicle_id = req->vehicle_id();
      }
      if (p.role == Role::kVehicle) {
        if (f.vehicle_id && *f.vehicle_id != p.vehicle_id) {
          return Status(StatusCode::kPermissionDenied,
                        "a vehicle token lists only its own jobs (vehicle_id '" + p.vehicle_id + "')");
        }
        f.vehicle_id = p.vehicle_id;
      }
      if (!JobState_IsValid(req->state())) return Status::InvalidArgument("state is not a JobState");
      if (req->state() != JOB_STATE_UNSPECIFIED) f.state = FromProto(req->state());
      if (req->limit() > 1000) return Status::InvalidArgument("limit must be <= 1000");
      const uint32_t page = PageSize(req->page_size(), req->limit(), 100, 1000);
      HDMAP_ASSIGN_OR_RETURN(f.after, DecodeTimeIdCursor(req->page_token(), "ListJobs", *req));
      f.limit = page + 1;  // one more tells whether another page follows
      HDMAP_ASSIGN_OR_RETURN(std::vector<storage::Job> jobs, c_->stores->jobs->List(f));
      EndPage(&jobs, page, [&](const storage::Job& j) {
        resp->set_next_page_token(EncodePageToken("ListJobs", *req, {std::to_string(j.created_ns), j.job_id}));
      });
      for (const auto& j : jobs) {
        Job* out = resp->add_jobs();
        *out = ToProtoNoResult(j);
        if (req->include_results()) HDMAP_RETURN_IF_ERROR(ParseJobResult(j, out));
      }
      return Status::Ok();
    });
  }

  grpc::ServerWriteReactor<JobEvent>* WatchJob(grpc::CallbackServerContext* ctx, const WatchJobRequest* req) override {
    return NewWatchJobReactor(c_, ctx, req);
  }

  grpc::ServerUnaryReactor* CancelJob(grpc::CallbackServerContext* ctx, const CancelJobRequest* req,
                                      CancelJobResponse* resp) override {
    return Unary(ctx, Rpc::kCancelJob, [this, req, resp](const Principal& p) -> Status {
      HDMAP_ASSIGN_OR_RETURN(storage::Job j, LoadJob(req->job_id(), p));
      HDMAP_RETURN_IF_ERROR(c_->stores->jobs->Cancel(j.job_id));
      HDMAP_ASSIGN_OR_RETURN(j, c_->stores->jobs->Get(j.job_id));
      *resp->mutable_job() = ToProtoNoResult(j);
      return ParseJobResult(j, resp->mutable_job());
    });
  }

  grpc::ServerUnaryReactor* RevertJob(grpc::CallbackServerContext* ctx, const RevertJobRequest* req,
                                      RevertJobResponse* resp) override {
    return Unary(ctx, Rpc::kRevertJob, [this, req, resp](const Principal&) -> Status {
      HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, c_->GetMap(req->map_id(), "map_id"));
      HDMAP_RETURN_IF_ERROR(ValidateId(req->job_id(), "job_id"));
      HDMAP_ASSIGN_OR_RETURN(bool applied, c_->stores->tiles->IsJobApplied(m.map_id, req->job_id()));
      if (!applied) {
        return Status::FailedPrecondition("job " + req->job_id() + " was never applied to map " + m.map_id +
                                          ": nothing to revert");
      }
      // A worker runs it (workers::RevertJob). Idempotent: Enqueue returns the existing revert job
      // of the same map and target.
      HDMAP_ASSIGN_OR_RETURN(storage::Job j,
                             c_->stores->jobs->Enqueue(storage::JobSpec::Revert(m.map_id, req->job_id())));
      *resp->mutable_job() = ToProtoNoResult(j);
      return ParseJobResult(j, resp->mutable_job());
    });
  }

  // --------------------------------------------------------------------------------- tiles

  grpc::ServerUnaryReactor* ListTiles(grpc::CallbackServerContext* ctx, const ListTilesRequest* req,
                                      ListTilesResponse* resp) override {
    return Unary(ctx, Rpc::kListTiles, [this, req, resp](const Principal&) -> Status {
      HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, c_->GetMap(req->map_id(), "map_id"));
      HDMAP_ASSIGN_OR_RETURN(MapStatic ms, c_->GetMapStatic(m.map_id, "map_id"));
      HDMAP_ASSIGN_OR_RETURN(auto box, RegionToMapBox(req->region(), "region", ms.projector));
      if (req->at_map_version() > m.map_version) {
        return Status::OutOfRange("at_map_version " + std::to_string(req->at_map_version()) +
                                  " is beyond the map's version " + std::to_string(m.map_version));
      }
      storage::TileQuery q;
      q.map_id = m.map_id;
      if (box) q.bbox = std::make_pair(core::Vec3(box->min_x, box->min_y, 0), core::Vec3(box->max_x, box->max_y, 0));
      // The first page pins the map version (the latest unless asked), so that the pages of one
      // listing describe one state of the map however many jobs commit in between.
      uint64_t at = req->at_map_version() != 0 ? req->at_map_version() : m.map_version;
      if (!req->page_token().empty()) {
        HDMAP_ASSIGN_OR_RETURN(auto cursor, DecodePageToken(req->page_token(), "ListTiles", *req, 3));
        HDMAP_ASSIGN_OR_RETURN(at, ParseCursorUInt(cursor[0]));
        HDMAP_ASSIGN_OR_RETURN(int64_t ix, ParseCursorInt(cursor[1]));
        HDMAP_ASSIGN_OR_RETURN(int64_t iy, ParseCursorInt(cursor[2]));
        if (at > m.map_version || ix < INT32_MIN || ix > INT32_MAX || iy < INT32_MIN || iy > INT32_MAX) {
          return Status::InvalidArgument("page_token: malformed cursor");
        }
        q.after_key = core::TileKey{static_cast<int32_t>(ix), static_cast<int32_t>(iy)};
      }
      q.at_map_version = at;
      q.include_deleted = req->include_deleted();
      const uint32_t max = c_->config.limits.max_list_tiles;
      const uint32_t page = PageSize(req->page_size(), req->limit(), max, max);
      q.limit = page + 1;  // one more tells whether another page follows
      HDMAP_ASSIGN_OR_RETURN(std::vector<storage::TileVersionInfo> tiles, c_->stores->tiles->ListTiles(q));
      EndPage(&tiles, page, [&](const storage::TileVersionInfo& t) {
        resp->set_truncated(true);
        resp->set_next_page_token(EncodePageToken(
            "ListTiles", *req, {std::to_string(at), std::to_string(t.key.ix), std::to_string(t.key.iy)}));
      });
      for (const auto& t : tiles) *resp->add_tiles() = ToProto(t);
      resp->set_map_version(at);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* GetTile(grpc::CallbackServerContext* ctx, const GetTileRequest* req,
                                    GetTileResponse* resp) override {
    return Unary(ctx, Rpc::kGetTile, [this, req, resp](const Principal&) -> Status {
      HDMAP_RETURN_IF_ERROR(ValidateName(req->map_id(), "map_id"));
      HDMAP_RETURN_IF_ERROR(ValidateTileKey(req->key(), "key"));
      if (!TileProfile_IsValid(req->profile())) return Status::InvalidArgument("profile is not a TileProfile");
      const TileProfile profile = req->profile() == TILE_PROFILE_EXACT ? TILE_PROFILE_EXACT : TILE_PROFILE_COMPACT;
      const core::TileKey key = FromProto(req->key());
      auto info = c_->stores->tiles->GetTileInfo(req->map_id(), key, req->version());
      if (!info.ok()) {
        if (info.status().code() == StatusCode::kNotFound) {
          HDMAP_RETURN_IF_ERROR(c_->GetMap(req->map_id(), "map_id").status());  // names an unknown map
        }
        return Named(std::move(info), "tile",
                     req->map_id() + "/" + std::to_string(key.ix) + "," + std::to_string(key.iy))
            .status();
      }
      if (info->deleted) {
        return Status::NotFound("tile (" + std::to_string(key.ix) + ", " + std::to_string(key.iy) +
                                ") was deleted at version " + std::to_string(info->version));
      }
      HDMAP_ASSIGN_OR_RETURN(auto blob,
                             c_->TileBlob(req->map_id(), key, info->version, profile == TILE_PROFILE_EXACT ? 1 : 2));
      resp->set_blob(*blob);
      *resp->mutable_info() = ToProto(*info);
      resp->set_profile(profile);
      resp->set_content_hash(profile == TILE_PROFILE_EXACT ? info->exact_hash : info->compact_hash);
      return Status::Ok();
    });
  }

  grpc::ServerWriteReactor<TileUpdate>* FetchUpdatedTiles(grpc::CallbackServerContext* ctx,
                                                          const FetchUpdatedTilesRequest* req) override {
    return NewFetchTilesReactor(c_, ctx, req);
  }

  grpc::ServerWriteReactor<TileEvent>* WatchTiles(grpc::CallbackServerContext* ctx,
                                                  const WatchTilesRequest* req) override {
    return NewWatchTilesReactor(c_, ctx, req);
  }

  // ------------------------------------------------------------------------ change reports

  grpc::ServerUnaryReactor* ListChangeReports(grpc::CallbackServerContext* ctx, const ListChangeReportsRequest* req,
                                              ListChangeReportsResponse* resp) override {
    return Unary(ctx, Rpc::kListChangeReports, [this, req, resp](const Principal&) -> Status {
      HDMAP_ASSIGN_OR_RETURN(MapStatic ms, c_->GetMapStatic(req->map_id(), "map_id"));
      HDMAP_ASSIGN_OR_RETURN(auto box, RegionToMapBox(req->region(), "region", ms.projector));
      const auto& l = c_->config.limits;
      if (req->since_ns() < 0) return Status::InvalidArgument("since_ns is negative");
      if (req->until_ns() < 0) return Status::InvalidArgument("until_ns is negative");
      HDMAP_RETURN_IF_ERROR(ValidateTimestamp(req->since_ns(), "since_ns", l));
      HDMAP_RETURN_IF_ERROR(ValidateTimestamp(req->until_ns(), "until_ns", l));
      if (req->since_ns() != 0 && req->until_ns() != 0 && req->since_ns() > req->until_ns()) {
        return Status::InvalidArgument("since_ns is after until_ns");
      }
      if (!ChangeType_IsValid(req->type())) return Status::InvalidArgument("type is not a ChangeType");
      if (!RegionState_IsValid(req->state())) return Status::InvalidArgument("state is not a RegionState");
      if (!ReviewState_IsValid(req->review())) return Status::InvalidArgument("review is not a ReviewState");
      HDMAP_RETURN_IF_ERROR(ValidateFinite(req->min_confidence(), "min_confidence"));
      if (req->min_confidence() < 0 || req->min_confidence() > 1) {
        return Status::InvalidArgument("min_confidence must be in [0, 1]");
      }
      if (req->limit() > 1000) return Status::InvalidArgument("limit must be <= 1000");
      storage::ReportFilter f;
      f.map_id = req->map_id();
      if (box) f.bbox = std::make_pair(core::Vec3(box->min_x, box->min_y, 0), core::Vec3(box->max_x, box->max_y, 0));
      if (req->since_ns() != 0) f.since_ns = req->since_ns();
      if (req->until_ns() != 0) f.until_ns = req->until_ns();
      f.type = FromProto(req->type());
      f.state = FromProto(req->state());
      f.review = FromProto(req->review());
      f.min_confidence = req->min_confidence();
      const uint32_t page = PageSize(req->page_size(), req->limit(), 100, 1000);
      HDMAP_ASSIGN_OR_RETURN(f.after, DecodeTimeIdCursor(req->page_token(), "ListChangeReports", *req));
      f.limit = page + 1;  // one more tells whether another page follows
      HDMAP_ASSIGN_OR_RETURN(std::vector<storage::ChangeRegion> regions, c_->stores->reports->ListRegions(f));
      EndPage(&regions, page, [&](const storage::ChangeRegion& r) {
        resp->set_next_page_token(
            EncodePageToken("ListChangeReports", *req, {std::to_string(r.last_seen_ns), r.region_id}));
      });
      for (const auto& r : regions) *resp->add_regions() = ToProto(r);
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* GetChangeReport(grpc::CallbackServerContext* ctx, const GetChangeReportRequest* req,
                                            GetChangeReportResponse* resp) override {
    return Unary(ctx, Rpc::kGetChangeReport, [this, req, resp](const Principal&) -> Status {
      const bool by_report = !req->report_id().empty();
      const bool by_region = !req->region_id().empty();
      if (by_report == by_region) return Status::InvalidArgument("give exactly one of report_id or region_id");
      if (by_report) {
        HDMAP_RETURN_IF_ERROR(ValidateId(req->report_id(), "report_id"));
        HDMAP_ASSIGN_OR_RETURN(storage::ChangeReport r,
                               Named(c_->stores->reports->GetReport(req->report_id()), "report", req->report_id()));
        *resp->mutable_report() = ToProto(r);
        return Status::Ok();
      }
      HDMAP_RETURN_IF_ERROR(c_->GetMap(req->map_id(), "map_id").status());
      HDMAP_RETURN_IF_ERROR(ValidateId(req->region_id(), "region_id"));
      HDMAP_ASSIGN_OR_RETURN(
          storage::ChangeRegion r,
          Named(c_->stores->reports->GetRegion(req->map_id(), req->region_id()), "region", req->region_id()));
      *resp->mutable_region() = ToProto(r);
      if (req->include_held_tiles() && !req->include_evidence()) {
        return Status::InvalidArgument("include_held_tiles needs include_evidence");
      }
      if (req->include_evidence()) {
        HDMAP_ASSIGN_OR_RETURN(MapStatic ms, c_->GetMapStatic(req->map_id(), "map_id"));
        HDMAP_ASSIGN_OR_RETURN(*resp->mutable_evidence(),
                               EvidenceToProto(r, ms.tile_config.evidence_resolution, req->include_held_tiles()));
      }
      return Status::Ok();
    });
  }

  grpc::ServerUnaryReactor* ReviewChange(grpc::CallbackServerContext* ctx, const ReviewChangeRequest* req,
                                         ReviewChangeResponse* resp) override {
    return Unary(ctx, Rpc::kReviewChange, [this, req, resp](const Principal& p) -> Status {
      HDMAP_ASSIGN_OR_RETURN(storage::MapInfo m, c_->GetMap(req->map_id(), "map_id"));
      HDMAP_RETURN_IF_ERROR(ValidateId(req->region_id(), "region_id"));
      storage::ReviewState decision;
      if (req->decision() == REVIEW_ACCEPT) {
        decision = storage::ReviewState::kAccepted;
      } else if (req->decision() == REVIEW_REJECT) {
        decision = storage::ReviewState::kRejected;
      } else {
        return Status::InvalidArgument("decision must be REVIEW_ACCEPT or REVIEW_REJECT");
      }
      if (req->comment().size() > 4096) return Status::InvalidArgument("comment is longer than 4096 bytes");
      HDMAP_RETURN_IF_ERROR(c_->stores->reports->Review(m.map_id, req->region_id(), decision, req->comment(), p.name));
      HDMAP_ASSIGN_OR_RETURN(storage::ChangeRegion r, Named(c_->stores->reports->GetRegion(m.map_id, req->region_id()),
                                                            "region", req->region_id()));
      *resp->mutable_region() = ToProto(r);
      const bool apply = m.review_policy == storage::ReviewPolicy::kReview &&
                         r.state == storage::RegionState::kConfirmed && r.review == storage::ReviewState::kAccepted;
      resp->set_apply_pending(apply);
      // A worker applies it (workers::ApplyReviewedRegion). Idempotent per region: Enqueue returns
      // the existing review-apply job of the same map and region.
      if (apply) {
        HDMAP_RETURN_IF_ERROR(c_->stores->jobs->Enqueue(storage::JobSpec::ReviewApply(m.map_id, r.region_id)).status());
      }
      return Status::Ok();
    });
  }

 private:
  // Authenticates on the calling (gRPC) thread, then runs `body` on the pool and finishes.
  template <typename Body>
  grpc::ServerUnaryReactor* Unary(grpc::CallbackServerContext* ctx, Rpc rpc, Body body) {
    auto* reactor = ctx->DefaultReactor();
    auto call = std::make_shared<CallLog>(c_->StartCall(ctx, RpcName(rpc)));
    auto principal = c_->Authenticate(ctx, rpc);
    if (!principal.ok()) {
      reactor->Finish(c_->LogFinish(*call, principal.status()));
      return reactor;
    }
    call->principal = principal->name;
    if (Status s = c_->RequireStore(); !s.ok()) {
      reactor->Finish(c_->LogFinish(*call, s));
      return reactor;
    }
    const bool posted = c_->executor->Post([this, reactor, call, p = *principal, body = std::move(body)]() mutable {
      reactor->Finish(c_->LogFinish(*call, body(p)));
    });
    if (!posted) {
      reactor->Finish(
          c_->LogFinish(*call, Status::Unavailable("server shutting down").WithReason("SERVER_SHUTTING_DOWN")));
    }
    return reactor;
  }

  // A job the principal may see. Errors: INVALID_ARGUMENT, NOT_FOUND, PERMISSION_DENIED.
  Result<storage::Job> LoadJob(const std::string& job_id, const Principal& p) {
    HDMAP_RETURN_IF_ERROR(ValidateId(job_id, "job_id"));
    HDMAP_ASSIGN_OR_RETURN(storage::Job j, Named(c_->stores->jobs->Get(job_id), "job", job_id));
    if (p.role == Role::kVehicle && j.vehicle_id != p.vehicle_id) {
      return Status(StatusCode::kPermissionDenied, "job " + job_id + " belongs to another vehicle")
          .WithReason("OTHER_VEHICLE")
          .WithResource("job", job_id);
    }
    return j;
  }

  static Status Settings(const MapSettings& s, storage::ReviewPolicy* policy, uint32_t* k, bool update = false) {
    switch (s.review_policy()) {
      case REVIEW_POLICY_UNSPECIFIED:
        if (!update) *policy = storage::ReviewPolicy::kAutoMerge;
        break;
      case REVIEW_POLICY_AUTO_MERGE:
        *policy = storage::ReviewPolicy::kAutoMerge;
        break;
      case REVIEW_POLICY_REVIEW:
        *policy = storage::ReviewPolicy::kReview;
        break;
      default:
        return Status::InvalidArgument("settings.review_policy is not a ReviewPolicy");
    }
    if (s.confirmations_k() > 1000) return Status::InvalidArgument("settings.confirmations_k must be in [1, 1000]");
    if (s.confirmations_k() != 0) {
      *k = s.confirmations_k();
    } else if (!update) {
      *k = 1;
    }
    return Status::Ok();
  }

  ServiceContext* c_;
};

}  // namespace

// -------------------------------------------------------------------------------- MapServer

struct MapServer::State {
  ServiceContext ctx;
  std::unique_ptr<MapServiceImpl> service;
  std::unique_ptr<grpc::Server> server;
  std::shared_ptr<std::function<void()>> sweep_keepalive;  // the periodic upload-expiry task
  std::vector<std::unique_ptr<workers::Worker>> workers;   // in-process job workers
  std::unique_ptr<MetricsEndpoint> metrics;                // GET /metrics (metrics.listen)
  std::unique_ptr<WebServer> web;                          // the review page (http.listen)
  std::shared_ptr<std::function<void()>> probe_keepalive;  // the periodic store health probe
  std::mutex shutdown_mu;
  bool shut_down = false;
};

namespace {

Result<std::string> ReadSmallFile(const std::string& path, const std::string& key) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(key + ": cannot read '" + path + "'");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

Result<std::unique_ptr<MapServer>> MapServer::Start(const ServerConfig& config) {
  if (config.storage.root.empty()) return Start(config, storage::Stores{});
  HDMAP_RETURN_IF_ERROR(ValidateServerConfig(config));
  std::error_code ec;
  std::filesystem::create_directories(config.storage.root, ec);
  if (ec) return Status::Unavailable("storage.root: cannot create '" + config.storage.root + "': " + ec.message());
  HDMAP_ASSIGN_OR_RETURN(storage::EmbeddedStoreConfig store_config, MakeStoreConfig(config));
  HDMAP_ASSIGN_OR_RETURN(storage::Stores stores, storage::OpenEmbeddedStore(store_config));
  return Start(config, std::move(stores));
}

Result<std::unique_ptr<MapServer>> MapServer::Start(const ServerConfig& config, storage::Stores stores) {
  HDMAP_RETURN_IF_ERROR(ValidateServerConfig(config));
  std::unique_ptr<MapServer> s(new MapServer());
  s->state_ = std::make_unique<State>();
  ServiceContext& ctx = s->state_->ctx;
  ctx.config = config;
  ctx.start_ns = NowNs();
  ctx.log = std::make_shared<spdlog::logger>("hdmapd", std::make_shared<spdlog::sinks::stderr_sink_mt>());
  ctx.log->set_pattern("%Y-%m-%dT%H:%M:%S.%e%z level=%l %v");
  ctx.log->set_level(spdlog::level::from_str(config.log_level));
  const bool have_store = stores.tiles && stores.logs && stores.jobs && stores.reports;
  if (have_store) ctx.stores = std::move(stores);
  if (config.auth.enabled) {
    if (!config.auth.tokens_file.empty()) {
      HDMAP_ASSIGN_OR_RETURN(TokenStore t, TokenStore::Load(config.auth.tokens_file));
      ctx.tokens = std::move(t);
    } else if (have_store) {
      return Status::InvalidArgument(
          "auth.tokens_file: required when auth.enabled is true (or set auth.enabled: false)");
    }
  } else {
    ctx.log->warn("event=auth_disabled msg=\"auth.enabled is false: every caller is admin; development only\"");
  }
  ctx.frame_limits.max_points = config.limits.max_points_per_frame;
  ctx.frame_limits.min_timestamp_ns = config.limits.min_timestamp_ns;
  ctx.frame_limits.max_timestamp_ns = config.limits.max_timestamp_ns;
  ctx.executor = std::make_unique<Executor>(config.worker_threads);
  if (config.tile_cache_bytes > 0) ctx.blobs = std::make_unique<BlobCache>(config.tile_cache_bytes);

  std::shared_ptr<grpc::ServerCredentials> creds = grpc::InsecureServerCredentials();
  if (!config.tls.cert_file.empty()) {
    HDMAP_ASSIGN_OR_RETURN(std::string cert, ReadSmallFile(config.tls.cert_file, "tls.cert_file"));
    HDMAP_ASSIGN_OR_RETURN(std::string key, ReadSmallFile(config.tls.key_file, "tls.key_file"));
    grpc::SslServerCredentialsOptions opts;
    opts.pem_key_cert_pairs.push_back({key, cert});
    creds = grpc::SslServerCredentials(opts);
  }

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  s->state_->service = std::make_unique<MapServiceImpl>(&ctx);
  grpc::ServerBuilder builder;
  builder.AddListeningPort(config.listen_address, creds, &s->port_);
  builder.RegisterService(s->state_->service.get());
  builder.SetMaxReceiveMessageSize(static_cast<int>(config.limits.max_message_bytes));
  builder.SetMaxSendMessageSize(static_cast<int>(config.limits.max_message_bytes));
  // Clients ping every 20 s during long streams (hdmap_client); accept that, and ping idle
  // clients ourselves so a vanished vehicle's upload stream ends (and is checkpointed).
  // A second server on a taken port fails instead of silently sharing it (gRPC sets SO_REUSEPORT).
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddChannelArgument(GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 10000);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, 60000);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 20000);
  s->state_->server = builder.BuildAndStart();
  if (!s->state_->server || s->port_ == 0) {
    ctx.executor->Stop();
    return Status::Unavailable("cannot listen on " + config.listen_address);
  }
  if (!config.metrics.listen.empty()) {
    const ServiceContext* c = &ctx;
    auto endpoint = MetricsEndpoint::Start(config.metrics.listen, [c] { return c->RenderMetrics(); });
    if (!endpoint.ok()) {
      s->state_->server->Shutdown();
      ctx.executor->Stop();
      return endpoint.status();
    }
    s->state_->metrics = std::move(*endpoint);
    ctx.log->info("event=metrics_listening port={}", s->state_->metrics->port());
  }
  if (!config.http.listen.empty()) {
    WebOptions wo;
    wo.http = config.http;
    wo.cert_file = config.tls.cert_file;
    wo.key_file = config.tls.key_file;
    wo.auth_enabled = config.auth.enabled;
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(-1);
    wo.channel = s->state_->server->InProcessChannel(args);
    const ServiceContext* c = &ctx;
    wo.authenticate = [c](const std::string& token) -> Result<Principal> {
      if (!c->tokens) return Status(StatusCode::kUnauthenticated, "this server has no API tokens configured");
      return c->tokens->Authenticate(token);
    };
    auto web = WebServer::Start(std::move(wo));
    if (!web.ok()) {
      if (s->state_->metrics) s->state_->metrics->Stop();
      s->state_->server->Shutdown();
      ctx.executor->Stop();
      return web.status();
    }
    s->state_->web = std::move(*web);
    ctx.log->info("event=http_listening port={} tls={}", s->state_->web->port(),
                  config.tls.cert_file.empty() ? "off" : "on");
  }
  auto* health = s->state_->server->GetHealthCheckService();
  health->SetServingStatus(true);
  health->SetServingStatus("hdmap.v1.MapService", true);
  ctx.health = health;
  if (ctx.stores) {  // the store probe reschedules itself until the executor stops
    ServiceContext* c = &ctx;
    const auto every = std::chrono::milliseconds(config.health_probe_ms);
    auto probe = std::make_shared<std::function<void()>>();
    *probe = [c, every, weak = std::weak_ptr<std::function<void()>>(probe)]() {
      c->ProbeStore();
      if (auto self = weak.lock(); self && !c->stopping.load()) c->executor->PostAfter(every, *self);
    };
    s->state_->probe_keepalive = probe;
    ctx.executor->PostAfter(every, *probe);
  }
  if (ctx.stores) {
    ServiceContext* c = &ctx;
    const auto interval = std::chrono::seconds(config.uploads.sweep_interval_s);
    // The sweep reschedules itself until the executor stops.
    auto sweep = std::make_shared<std::function<void()>>();
    *sweep = [c, interval, weak = std::weak_ptr<std::function<void()>>(sweep)]() {
      c->SweepUploads();
      c->SweepBlobs(false);
      if (auto self = weak.lock(); self && !c->stopping.load()) c->executor->PostAfter(interval, *self);
    };
    s->state_->sweep_keepalive = sweep;
    ctx.executor->PostAfter(interval, *sweep);
    // Watchers look again as soon as the store changes (this process's commits and job updates;
    // on PostgreSQL every process's), not only at their poll interval.
    if (ctx.stores->changes) ctx.feed_subscription = ctx.stores->changes->Subscribe([c] { c->WakeWatchers(); });
    // In-process workers: the map's geo-referencing comes from its stored projector YAML.
    const workers::ProjectorFn projector = workers::StoredProjector();
    for (int i = 0; i < config.workers.threads; ++i) {
      workers::WorkerConfig wc =
          MakeWorkerConfig(config.workers, "hdmapd-" + std::to_string(::getpid()) + "-" + std::to_string(i));
      wc.log_line = [log = ctx.log](const std::string& line) { log->info("{}", line); };
      auto w = std::make_unique<workers::Worker>(*ctx.stores, projector, wc);
      w->Start();
      s->state_->workers.push_back(std::move(w));
    }
  }
  ctx.log->info("event=listening port={} tls={} auth={} store={} metadata={} version={}", s->port_,
                config.tls.cert_file.empty() ? "off" : "on", config.auth.enabled ? "on" : "off",
                have_store ? (config.storage.root.empty() ? "given" : config.storage.root) : "none",
                stores.metadata.empty() ? "none" : stores.metadata, hdmap::kVersion);
  return s;
}

MapServer::~MapServer() { Shutdown(); }

int MapServer::metrics_port() const { return state_ && state_->metrics ? state_->metrics->port() : 0; }
int MapServer::http_port() const { return state_ && state_->web ? state_->web->port() : 0; }

void MapServer::Shutdown(int64_t deadline_ms) {
  if (!state_) return;
  std::lock_guard<std::mutex> lock(state_->shutdown_mu);
  if (state_->shut_down) return;
  state_->shut_down = true;
  ServiceContext& ctx = state_->ctx;
  if (deadline_ms < 0) deadline_ms = ctx.config.shutdown_grace_ms;
  if (state_->server) {
    ctx.log->info("event=shutdown_begin grace_ms={}", deadline_ms);
    {
      std::lock_guard<std::mutex> health_lock(ctx.health_mu);
      state_->server->GetHealthCheckService()->SetServingStatus(false);
      ctx.stopping.store(true);
    }
    ctx.StopStreams();
    if (state_->web) state_->web->Stop();  // its requests call the gRPC service: before it stops
    state_->server->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(deadline_ms));
    state_->server->Wait();
    state_->server.reset();
  }
  if (state_->metrics) state_->metrics->Stop();
  // Workers stop at their job's next progress report; an interrupted job's lease expires and it
  // runs again (its commit is atomic, so nothing half-done is left).
  for (auto& w : state_->workers) w->Stop();
  state_->workers.clear();
  if (ctx.stores && ctx.stores->changes && ctx.feed_subscription != 0) {
    ctx.stores->changes->Unsubscribe(ctx.feed_subscription);
  }
  if (ctx.executor) ctx.executor->Stop();
  if (ctx.log) {
    ctx.log->info("event=shutdown_done");
    ctx.log->flush();
  }
}

void MapServer::RunMaintenance() {
  if (!state_) return;
  state_->ctx.SweepUploads();
  state_->ctx.SweepBlobs(true);
}

void MapServer::Wait() {
  if (state_ && state_->server) state_->server->Wait();
}

}  // namespace hdmap::server
