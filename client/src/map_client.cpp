#include "hdmap/client/map_client.hpp"

#include <grpcpp/grpcpp.h>
#include "hdmap/digest/sha256.hpp"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <fstream>
#include <functional>
#include <mutex>
#include <thread>

#include "grpc/health/v1/health.grpc.pb.h"
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/errordetails/error_details.hpp"
#include "hdmap/logformat/log_format.hpp"
#include "hdmap/v1/drive_log.pb.h"
#include "hdmap/v1/map_service.grpc.pb.h"

namespace hdmap::client {
namespace {

using namespace hdmap::v1;
using Clock = std::chrono::steady_clock;

// The server's code as sent (every canonical gRPC code has a StatusCode of the same number).
Status FromGrpc(const grpc::Status& s) {
  if (s.ok()) return Status::Ok();
  const int code = static_cast<int>(s.error_code());
  if (code < 0 || code > static_cast<int>(StatusCode::kUnauthenticated)) {
    return Status(StatusCode::kUnknown, "gRPC code " + std::to_string(code) + ": " + s.error_message());
  }
  Status out(static_cast<StatusCode>(code), s.error_message());
  // The server's google.rpc.Status details (untrusted bytes: undecodable ones are ignored).
  if (auto detail = errordetails::Decode(s.error_details())) out = out.WithDetail(std::move(*detail));
  return out;
}

// An upload attempt failed with a code worth reconnecting for (a stalled stream that ran into
// its deadline resumes from the server's durable offset like a dropped one).
bool Retryable(StatusCode c) {
  return c == StatusCode::kUnavailable || c == StatusCode::kCancelled || c == StatusCode::kAborted ||
         c == StatusCode::kDeadlineExceeded;
}

// The page size to ask for when paging through a listing: the caller's page_size (0: the
// server's default), but no more than what is left of the caller's cap (`limit`, 0 = none).
uint32_t PageSizeFor(uint32_t page_size, uint32_t limit, size_t have) {
  if (limit == 0) return page_size;
  const auto left = static_cast<uint32_t>(limit - std::min<size_t>(have, limit));
  return page_size == 0 ? left : std::min(page_size, left);
}

// The items of a paged listing (AIP-158): `call` per page until the last page or the request's
// `limit` (0 = everything); `items` is the response's repeated field.
template <class Item, class Req, class Resp>
Result<std::vector<Item>> CollectPages(Req req, const std::function<Status(const Req&, Resp&)>& call,
                                       const std::function<google::protobuf::RepeatedPtrField<Item>&(Resp&)>& items) {
  const uint32_t cap = req.limit(), page_size = req.page_size();
  req.set_limit(0);
  std::vector<Item> out;
  while (true) {
    req.set_page_size(PageSizeFor(page_size, cap, out.size()));
    Resp resp;
    HDMAP_RETURN_IF_ERROR(call(req, resp));
    for (auto& x : items(resp)) {
      if (cap != 0 && out.size() >= cap) break;
      out.push_back(std::move(x));
    }
    if (resp.next_page_token().empty() || (cap != 0 && out.size() >= cap)) return out;
    req.set_page_token(resp.next_page_token());
  }
}

}  // namespace

// ------------------------------------------------------------------------------ log files

Result<LogFileInfo> InspectLogFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": cannot open");
  LogFileInfo info;
  // The file header and the header chunk (docs/formats.md "Drive logs"), checked by storage/log's
  // framing: read the two fixed-size headers, then the header chunk's payload.
  constexpr uint64_t kMaxHeaderChunkBytes = 16u << 20;
  std::string head(storage::kFileHeaderBytes + storage::kChunkHeaderBytes, '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  head.resize(static_cast<size_t>(in.gcount()));
  if (head.size() >= storage::kFileHeaderBytes + storage::kChunkHeaderBytes) {
    auto ch =
        storage::DecodeChunkHeader(reinterpret_cast<const unsigned char*>(head.data()) + storage::kFileHeaderBytes);
    if (ch.ok() && ch->payload_bytes <= kMaxHeaderChunkBytes) {
      std::string payload(ch->payload_bytes, '\0');
      in.read(payload.data(), static_cast<std::streamsize>(payload.size()));
      head.append(payload.data(), static_cast<size_t>(in.gcount()));
    }
  }
  DriveLogHeader h;
  bool have_header = false;
  uint64_t offset = 0;
  // `head` ends with the header chunk: the callback sees at most that one chunk.
  auto scanned = storage::ScanChunks(head, &offset, kMaxHeaderChunkBytes, [&](const storage::ChunkView& c) {
    if (c.type != static_cast<uint32_t>(storage::ChunkType::kHeader)) {
      return Status::DataLoss("the first chunk is not a header (type " + std::to_string(c.type) + ")");
    }
    if (!h.ParseFromArray(c.payload.data(), static_cast<int>(c.payload.size()))) {
      return Status::DataLoss("unparsable DriveLogHeader");
    }
    have_header = true;
    return Status::Ok();
  });
  if (!scanned.ok()) return scanned.status().WithContext(path);
  if (!have_header) return Status::DataLoss(path + ": truncated before the end of its header chunk");
  info.log_id = h.log_id();
  info.vehicle_id = h.vehicle_id();
  info.map_id = h.map_id();
  // Whole-file SHA-256.
  in.clear();
  in.seekg(0);
  digest::Sha256 sha;
  std::vector<char> buf(1 << 20);
  uint64_t total = 0;
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const auto n = in.gcount();
    if (n <= 0) break;
    sha.Update(std::string_view(buf.data(), static_cast<size_t>(n)));
    total += static_cast<uint64_t>(n);
  }
  info.sha256_hex = sha.FinalHex();
  info.size_bytes = total;
  return info;
}

// -------------------------------------------------------------------------------- client

struct MapClient::State {
  ClientConfig config;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<MapService::Stub> stub;

  void Prepare(grpc::ClientContext& ctx, bool stream = false) const {
    if (stream) {
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(config.stream_deadline_s));
    } else {
      ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(config.deadline_ms));
    }
    if (!config.token.empty()) ctx.AddMetadata("authorization", "Bearer " + config.token);
  }
};

std::unique_ptr<MapClient> MapClient::Connect(const std::string& address, const ClientConfig& config) {
  std::unique_ptr<MapClient> c(new MapClient());
  c->state_ = std::make_unique<State>();
  c->state_->config = config;
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(static_cast<int>(config.max_message_bytes));
  args.SetMaxSendMessageSize(static_cast<int>(config.max_message_bytes));
  // Detect a dead connection during long uploads and watches.
  args.SetInt(GRPC_ARG_KEEPALIVE_TIME_MS, 20000);
  args.SetInt(GRPC_ARG_KEEPALIVE_TIMEOUT_MS, 10000);
  if (!config.tls_server_name.empty()) args.SetSslTargetNameOverride(config.tls_server_name);
  std::shared_ptr<grpc::ChannelCredentials> creds;
  if (config.tls) {
    grpc::SslCredentialsOptions opts;
    opts.pem_root_certs = config.ca_cert_pem;
    creds = grpc::SslCredentials(opts);
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  c->state_->channel = grpc::CreateCustomChannel(address, creds, args);
  c->state_->stub = MapService::NewStub(c->state_->channel);
  return c;
}

MapClient::~MapClient() = default;

const ClientConfig& MapClient::config() const { return state_->config; }

Result<ServerInfo> MapClient::GetServerInfo() {
  grpc::ClientContext ctx;
  state_->Prepare(ctx);
  GetServerInfoRequest req;
  GetServerInfoResponse resp;
  HDMAP_RETURN_IF_ERROR(FromGrpc(state_->stub->GetServerInfo(&ctx, req, &resp)).WithContext("GetServerInfo"));
  ServerInfo info;
  info.version = resp.version();
  info.start_time_ns = resp.start_time_ns();
  info.features.assign(resp.features().begin(), resp.features().end());
  return info;
}

Result<std::string> MapClient::CheckHealth(const std::string& service) {
  grpc::ClientContext ctx;
  state_->Prepare(ctx);
  grpc::health::v1::HealthCheckRequest req;
  req.set_service(service);
  grpc::health::v1::HealthCheckResponse resp;
  auto stub = grpc::health::v1::Health::NewStub(state_->channel);
  HDMAP_RETURN_IF_ERROR(FromGrpc(stub->Check(&ctx, req, &resp)).WithContext("Health.Check"));
  return grpc::health::v1::HealthCheckResponse::ServingStatus_Name(resp.status());
}

#define HDMAP_UNARY(Method, req, resp)                                                             \
  do {                                                                                             \
    grpc::ClientContext ctx_;                                                                      \
    state_->Prepare(ctx_);                                                                         \
    HDMAP_RETURN_IF_ERROR(FromGrpc(state_->stub->Method(&ctx_, req, &resp)).WithContext(#Method)); \
  } while (false)

Result<MapInfo> MapClient::CreateMap(const CreateMapRequest& request) {
  CreateMapResponse resp;
  HDMAP_UNARY(CreateMap, request, resp);
  return resp.map();
}

Result<std::vector<MapInfo>> MapClient::ListMaps() {
  std::vector<MapInfo> out;
  ListMapsRequest req;
  while (true) {
    ListMapsResponse resp;
    HDMAP_UNARY(ListMaps, req, resp);
    for (auto& m : *resp.mutable_maps()) out.push_back(std::move(m));
    if (resp.next_page_token().empty()) return out;
    req.set_page_token(resp.next_page_token());
  }
}

Result<MapInfo> MapClient::GetMapInfo(const std::string& map_id) {
  GetMapInfoRequest req;
  req.set_map_id(map_id);
  GetMapInfoResponse resp;
  HDMAP_UNARY(GetMapInfo, req, resp);
  return resp.map();
}

Result<MapInfo> MapClient::UpdateMapSettings(const std::string& map_id, const MapSettings& settings,
                                             const std::vector<std::string>& update_mask) {
  UpdateMapSettingsRequest req;
  req.set_map_id(map_id);
  *req.mutable_settings() = settings;
  for (const auto& p : update_mask) req.mutable_update_mask()->add_paths(p);
  UpdateMapSettingsResponse resp;
  HDMAP_UNARY(UpdateMapSettings, req, resp);
  return resp.map();
}

Result<ImportBaseMapResponse> MapClient::ImportBaseMap(const std::string& map_id, const std::string& import_id,
                                                       bool replace,
                                                       const std::function<Result<bool>(ImportTile*)>& next) {
  grpc::ClientContext ctx;
  state_->Prepare(ctx, /*stream=*/true);
  ImportBaseMapResponse resp;
  auto writer = state_->stub->ImportBaseMap(&ctx, &resp);
  ImportBaseMapRequest req;
  auto* b = req.mutable_begin();
  b->set_map_id(map_id);
  b->set_import_id(import_id);
  b->set_replace(replace);
  bool ok = writer->Write(req);
  Status local;
  while (ok) {
    req.Clear();
    auto more = next(req.mutable_tile());
    if (!more.ok()) {
      local = more.status();
      ctx.TryCancel();
      break;
    }
    if (!*more) break;
    ok = writer->Write(req);
  }
  if (local.ok()) writer->WritesDone();
  const grpc::Status s = writer->Finish();
  HDMAP_RETURN_IF_ERROR(local);
  HDMAP_RETURN_IF_ERROR(FromGrpc(s).WithContext("ImportBaseMap"));
  return resp;
}

Result<ImportBaseMapResponse> MapClient::ImportBaseMap(const std::string& map_id, const std::string& import_id,
                                                       bool replace, const std::vector<std::string>& exact_blobs) {
  size_t i = 0;
  return ImportBaseMap(map_id, import_id, replace, [&](ImportTile* t) -> Result<bool> {
    if (i >= exact_blobs.size()) return false;
    const std::string& blob = exact_blobs[i];
    auto h = codec::ReadHeader(blob);
    if (!h.ok()) return h.status().WithContext("tile blob " + std::to_string(i));
    t->mutable_key()->set_ix(h->key.ix);
    t->mutable_key()->set_iy(h->key.iy);
    t->set_exact_blob(blob);
    ++i;
    return true;
  });
}

// ------------------------------------------------------------------------------- uploads

namespace {

struct AttemptResult {
  Status status;
  bool committed = false;
  bool duplicate = false;
  std::string upload_id, job_id;
  uint64_t acked = 0;
  uint64_t sent = 0;
};

using UploadStream = grpc::ClientReaderWriter<UploadDriveLogRequest, UploadDriveLogResponse>;

// Sends the file's bytes from `progress.resumed_from` on, with at most window_bytes not yet
// acknowledged (acks are read on a second thread so chunks stay in flight), then commits.
void SendChunksAndCommit(UploadStream& stream, grpc::ClientContext& ctx, const LogFileInfo& file,
                         const std::string& path, std::ifstream& in, const UploadOptions& options,
                         UploadProgress progress, AttemptResult* a) {
  const uint64_t start = progress.resumed_from;
  std::mutex mu;
  std::condition_variable cv;
  uint64_t acked = start;  // Guarded by mu
  bool reader_done = false, committed = false;
  std::string job_id;
  std::thread reader([&] {
    UploadDriveLogResponse r;
    while (stream.Read(&r)) {
      std::lock_guard<std::mutex> lock(mu);
      acked = std::max<uint64_t>(acked, r.durable_offset());
      if (r.state() == UPLOAD_COMMITTED) {
        committed = true;
        job_id = r.job_id();
      }
      cv.notify_all();
    }
    std::lock_guard<std::mutex> lock(mu);
    reader_done = true;
    cv.notify_all();
  });
  const auto t0 = Clock::now();
  auto report = [&](uint64_t acked_now) {
    if (!options.on_progress) return;
    progress.acked_bytes = acked_now;
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    progress.mb_per_s = s > 0 ? (acked_now - start) / 1e6 / s : 0.0;
    progress.eta_s = progress.mb_per_s > 0 ? (file.size_bytes - acked_now) / 1e6 / progress.mb_per_s : 0.0;
    options.on_progress(progress);
  };
  UploadDriveLogRequest req;
  uint64_t off = start;
  std::string buf;
  bool write_ok = true;
  Status local;
  while (write_ok && off < file.size_bytes) {
    uint64_t acked_now;
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait(lock, [&] { return reader_done || off - acked < options.window_bytes; });
      if (reader_done) break;
      acked_now = acked;
    }
    report(acked_now);
    const uint64_t n = std::min<uint64_t>(options.chunk_bytes, file.size_bytes - off);
    buf.resize(n);
    in.clear();
    in.seekg(static_cast<std::streamoff>(off));
    if (!in.read(buf.data(), static_cast<std::streamsize>(n))) {
      local = Status::DataLoss(path + ": read failed at offset " + std::to_string(off) + " (file changed?)");
      break;
    }
    req.Clear();
    req.mutable_chunk()->set_offset(off);
    req.mutable_chunk()->set_data(buf);
    write_ok = stream.Write(req);
    if (write_ok) {
      off += n;
      a->sent += n;
    }
  }
  if (local.ok() && write_ok && off == file.size_bytes) {
    {
      std::unique_lock<std::mutex> lock(mu);
      cv.wait(lock, [&] { return reader_done || acked >= file.size_bytes; });
    }
    report(std::min<uint64_t>(acked, file.size_bytes));
    req.Clear();
    req.mutable_commit();
    if (stream.Write(req)) stream.WritesDone();
  } else if (!local.ok()) {
    ctx.TryCancel();
  } else {
    stream.WritesDone();
  }
  reader.join();
  a->status = FromGrpc(stream.Finish());
  if (!local.ok()) a->status = local;
  a->acked = acked;
  a->committed = committed;
  a->job_id = job_id;
  a->upload_id = progress.upload_id;
  if (a->status.ok() && !committed) a->status = Status::Unavailable("the upload stream ended before the commit");
}

// One connection's worth of an upload: begin (a new upload, or resuming `*upload_id`), then the
// bytes the server does not hold yet and the commit. Sets `*upload_id` once the server named it.
AttemptResult UploadAttempt(MapService::Stub& stub, grpc::ClientContext& ctx, const LogFileInfo& file,
                            const std::string& path, std::ifstream& in, const UploadOptions& options, int reconnects,
                            std::string* upload_id) {
  AttemptResult a;
  auto stream = stub.UploadDriveLog(&ctx);
  UploadDriveLogRequest req;
  auto* b = req.mutable_begin();
  if (!upload_id->empty()) {
    b->set_upload_id(*upload_id);
  } else {
    b->set_log_id(file.log_id);
    b->set_vehicle_id(file.vehicle_id);
    b->set_map_id(file.map_id);
    b->set_size_bytes(file.size_bytes);
    b->set_sha256_hex(file.sha256_hex);
  }
  UploadDriveLogResponse resp;
  if (!stream->Write(req) || !stream->Read(&resp)) {
    a.status = FromGrpc(stream->Finish());
    if (a.status.ok()) a.status = Status::Unavailable("the upload stream closed during begin");
    return a;
  }
  if (resp.duplicate() || resp.state() == UPLOAD_COMMITTED) {
    stream->WritesDone();
    a.status = FromGrpc(stream->Finish());
    a.committed = true;
    a.duplicate = resp.duplicate();
    a.upload_id = resp.upload_id();
    a.job_id = resp.job_id();
    return a;
  }
  *upload_id = resp.upload_id();
  UploadProgress p;
  p.upload_id = *upload_id;
  p.total_bytes = file.size_bytes;
  p.resumed_from = resp.durable_offset();
  p.reconnects = reconnects;
  SendChunksAndCommit(*stream, ctx, file, path, in, options, p, &a);
  return a;
}

}  // namespace

Result<UploadResult> MapClient::UploadLog(const std::string& path, const UploadOptions& options) {
  HDMAP_ASSIGN_OR_RETURN(LogFileInfo file, InspectLogFile(path));
  if (options.chunk_bytes == 0 || options.window_bytes < options.chunk_bytes) {
    return Status::InvalidArgument("UploadOptions: chunk_bytes must be > 0 and <= window_bytes");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": cannot open");
  UploadResult result;
  result.log_id = file.log_id;
  result.bytes = file.size_bytes;
  const auto t_start = Clock::now();
  std::string upload_id;
  int backoff_ms = options.initial_backoff_ms;
  Status last;
  for (int attempt = 0; attempt < std::max(1, options.max_attempts); ++attempt) {
    if (attempt > 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(backoff_ms));
      backoff_ms = std::min(backoff_ms * 2, 5000);
      ++result.reconnects;
    }
    grpc::ClientContext ctx;
    state_->Prepare(ctx, /*stream=*/true);
    const AttemptResult a = UploadAttempt(*state_->stub, ctx, file, path, in, options, result.reconnects, &upload_id);
    result.bytes_sent += a.sent;
    if (a.committed && a.status.ok()) {
      result.upload_id = a.upload_id.empty() ? upload_id : a.upload_id;
      result.job_id = a.job_id;
      result.duplicate = a.duplicate;
      result.seconds = std::chrono::duration<double>(Clock::now() - t_start).count();
      result.mb_per_s = result.seconds > 0 ? file.size_bytes / 1e6 / result.seconds : 0.0;
      return result;
    }
    last = a.status;
    if (!Retryable(last.code())) break;
  }
  return last.WithContext("UploadDriveLog " + path);
}

Result<UploadInfo> MapClient::GetUpload(const std::string& upload_id) {
  GetUploadRequest req;
  req.set_upload_id(upload_id);
  GetUploadResponse resp;
  HDMAP_UNARY(GetUpload, req, resp);
  return resp.upload();
}

// ---------------------------------------------------------------------------------- jobs

Result<Job> MapClient::GetJob(const std::string& job_id) {
  GetJobRequest req;
  req.set_job_id(job_id);
  GetJobResponse resp;
  HDMAP_UNARY(GetJob, req, resp);
  return resp.job();
}

Result<std::vector<Job>> MapClient::ListJobs(const ListJobsRequest& request) {
  return CollectPages<Job, ListJobsRequest, ListJobsResponse>(
      request,
      [this](const ListJobsRequest& req, ListJobsResponse& resp) -> Status {
        HDMAP_UNARY(ListJobs, req, resp);
        return Status::Ok();
      },
      [](ListJobsResponse & resp) -> auto& { return *resp.mutable_jobs(); });
}

Status MapClient::WatchJob(const std::string& job_id, const std::function<bool(const Job&)>& on_event) {
  grpc::ClientContext ctx;
  state_->Prepare(ctx, true);
  WatchJobRequest req;
  req.set_job_id(job_id);
  auto reader = state_->stub->WatchJob(&ctx, req);
  JobEvent ev;
  bool stopped = false;
  while (reader->Read(&ev)) {
    if (!on_event(ev.job())) {
      stopped = true;
      ctx.TryCancel();
      break;
    }
  }
  const grpc::Status s = reader->Finish();
  if (stopped) return Status::Ok();
  return FromGrpc(s).WithContext("WatchJob");
}

Result<Job> MapClient::CancelJob(const std::string& job_id) {
  CancelJobRequest req;
  req.set_job_id(job_id);
  CancelJobResponse resp;
  HDMAP_UNARY(CancelJob, req, resp);
  return resp.job();
}

Result<Job> MapClient::RevertJob(const std::string& map_id, const std::string& job_id) {
  RevertJobRequest req;
  req.set_map_id(map_id);
  req.set_job_id(job_id);
  RevertJobResponse resp;
  HDMAP_UNARY(RevertJob, req, resp);
  return resp.job();
}

// --------------------------------------------------------------------------------- tiles

Result<ListTilesResponse> MapClient::ListTiles(const ListTilesRequest& request) {
  ListTilesResponse out;
  ListTilesRequest req = request;
  req.set_limit(0);
  const size_t cap = request.limit();
  for (bool first = true;; first = false) {
    req.set_page_size(PageSizeFor(request.page_size(), request.limit(), out.tiles_size()));
    ListTilesResponse resp;
    HDMAP_UNARY(ListTiles, req, resp);
    if (first) out.set_map_version(resp.map_version());
    for (auto& t : *resp.mutable_tiles()) {
      if (cap != 0 && static_cast<size_t>(out.tiles_size()) >= cap) {
        out.set_truncated(true);  // this page held more than the cap: the caller can go on from here
        break;
      }
      *out.add_tiles() = std::move(t);
    }
    out.set_next_page_token(resp.next_page_token());
    if (resp.next_page_token().empty()) break;
    if (cap != 0 && static_cast<size_t>(out.tiles_size()) >= cap) {
      out.set_truncated(true);
      break;
    }
    req.set_page_token(resp.next_page_token());
  }
  if (!out.truncated()) out.clear_next_page_token();
  return out;
}

Result<GetTileResponse> MapClient::GetTile(const GetTileRequest& request) {
  GetTileResponse resp;
  HDMAP_UNARY(GetTile, request, resp);
  return resp;
}

Result<uint64_t> MapClient::FetchUpdatedTiles(const FetchUpdatedTilesRequest& request,
                                              const std::function<Status(TileUpdate&)>& on_update) {
  grpc::ClientContext ctx;
  state_->Prepare(ctx, true);
  auto reader = state_->stub->FetchUpdatedTiles(&ctx, request);
  TileUpdate u;
  Status local;
  bool done = false;
  uint64_t watermark = 0;
  while (reader->Read(&u)) {
    if (u.done()) {
      done = true;
      watermark = u.map_version();
      continue;
    }
    local = on_update(u);
    if (!local.ok()) {
      ctx.TryCancel();
      break;
    }
  }
  const grpc::Status s = reader->Finish();
  HDMAP_RETURN_IF_ERROR(local);
  HDMAP_RETURN_IF_ERROR(FromGrpc(s).WithContext("FetchUpdatedTiles"));
  if (!done) return Status::Unavailable("FetchUpdatedTiles: the stream ended without its final message");
  return watermark;
}

Status MapClient::WatchTiles(const WatchTilesRequest& request, const std::function<bool(const TileEvent&)>& on_event) {
  grpc::ClientContext ctx;
  state_->Prepare(ctx, true);
  auto reader = state_->stub->WatchTiles(&ctx, request);
  TileEvent ev;
  bool stopped = false;
  while (reader->Read(&ev)) {
    if (!on_event(ev)) {
      stopped = true;
      ctx.TryCancel();
      break;
    }
  }
  const grpc::Status s = reader->Finish();
  if (stopped) return Status::Ok();
  return FromGrpc(s).WithContext("WatchTiles");
}

// ------------------------------------------------------------------------ change reports

Result<std::vector<ChangeRegion>> MapClient::ListChangeReports(const ListChangeReportsRequest& request) {
  return CollectPages<ChangeRegion, ListChangeReportsRequest, ListChangeReportsResponse>(
      request,
      [this](const ListChangeReportsRequest& req, ListChangeReportsResponse& resp) -> Status {
        HDMAP_UNARY(ListChangeReports, req, resp);
        return Status::Ok();
      },
      [](ListChangeReportsResponse & resp) -> auto& { return *resp.mutable_regions(); });
}

Result<GetChangeReportResponse> MapClient::GetChangeReport(const GetChangeReportRequest& request) {
  GetChangeReportResponse resp;
  HDMAP_UNARY(GetChangeReport, request, resp);
  return resp;
}

Result<ReviewChangeResponse> MapClient::ReviewChange(const ReviewChangeRequest& request) {
  ReviewChangeResponse resp;
  HDMAP_UNARY(ReviewChange, request, resp);
  return resp;
}

#undef HDMAP_UNARY

}  // namespace hdmap::client
