#include "web_server.hpp"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/dynamic_message.h>
#include <google/protobuf/util/json_util.h>
#include <grpcpp/generic/generic_stub.h>

#include <chrono>
#include <cmath>
#include <future>
#include <list>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>
#include <unordered_map>

#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/core/geo/map_projector.hpp"
#include "hdmap/errordetails/error_details.hpp"
#include "hdmap/v1/map_service.pb.h"
#include "metrics.hpp"
#include "projection.hpp"
#include "tile_raster.hpp"
#include "web_assets.hpp"

// cpp-httplib last: its <resolv.h> defines macros that break other headers. Debian's build (and
// its pkg-config flags) has OpenSSL and zlib support: HTTPS, gzip'd replies.
#include <httplib.h>

namespace hdmap::server {
namespace {

namespace pb = google::protobuf;
using json = nlohmann::json;

constexpr const char* kService = "hdmap.v1.MapService";
constexpr const char* kCookie = "hdmap_session";

int HttpStatusOf(grpc::StatusCode c) {
  switch (c) {
    case grpc::StatusCode::OK:
      return 200;
    case grpc::StatusCode::INVALID_ARGUMENT:
    case grpc::StatusCode::FAILED_PRECONDITION:
    case grpc::StatusCode::OUT_OF_RANGE:
      return 400;
    case grpc::StatusCode::UNAUTHENTICATED:
      return 401;
    case grpc::StatusCode::PERMISSION_DENIED:
      return 403;
    case grpc::StatusCode::NOT_FOUND:
      return 404;
    case grpc::StatusCode::ALREADY_EXISTS:
    case grpc::StatusCode::ABORTED:
      return 409;
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return 429;
    case grpc::StatusCode::CANCELLED:
      return 499;
    case grpc::StatusCode::UNIMPLEMENTED:
      return 501;
    case grpc::StatusCode::UNAVAILABLE:
      return 503;
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return 504;
    default:
      return 500;
  }
}

void SendError(httplib::Response& res, grpc::StatusCode code, const std::string& message) {
  res.status = HttpStatusOf(code);
  json j = {{"code", std::string(StatusCodeName(static_cast<StatusCode>(code)))}, {"message", message}};
  res.set_content(j.dump(), "application/json");
}
// An error as JSON: code and message, and the detail's reason, field, resource {type, name} and
// retry_after_ms when it has them (docs/review.md).
void SendError(httplib::Response& res, const Status& s) {
  SendError(res, static_cast<grpc::StatusCode>(s.code()), s.message());
  const ErrorDetail* d = s.detail();
  if (!d) return;
  json j = json::parse(res.body);
  if (!d->reason.empty()) j["reason"] = d->reason;
  if (!d->field.empty()) j["field"] = d->field;
  if (!d->resource_type.empty()) j["resource"] = {{"type", d->resource_type}, {"name", d->resource_name}};
  if (d->retry_after_ms > 0) {
    j["retry_after_ms"] = d->retry_after_ms;
    res.set_header("Retry-After", std::to_string((d->retry_after_ms + 999) / 1000));
  }
  res.set_content(j.dump(), "application/json");
}

// A gRPC call's error, with the detail the service sent (google.rpc.Status).
Status FromGrpc(const grpc::Status& s) {
  Status out(static_cast<StatusCode>(s.error_code()), s.error_message());
  if (auto d = errordetails::Decode(s.error_details())) out = out.WithDetail(std::move(*d));
  return out;
}
void SendError(httplib::Response& res, const grpc::Status& s) { SendError(res, FromGrpc(s)); }

std::string CookieValue(const httplib::Request& req, const std::string& name) {
  const std::string all = req.get_header_value("Cookie");
  size_t pos = 0;
  while (pos < all.size()) {
    size_t end = all.find(';', pos);
    if (end == std::string::npos) end = all.size();
    std::string item = all.substr(pos, end - pos);
    const size_t b = item.find_first_not_of(' ');
    item = b == std::string::npos ? "" : item.substr(b);
    if (item.rfind(name + "=", 0) == 0) return item.substr(name.size() + 1);
    pos = end + 1;
  }
  return "";
}

pb::util::JsonPrintOptions PrintOptions() {
  pb::util::JsonPrintOptions o;
  o.preserve_proto_field_names = true;
  o.always_print_primitive_fields = true;
  o.always_print_enums_as_ints = false;
  return o;
}

// Cookie-borne requests must not come from another site: SameSite=Strict already keeps the cookie
// off cross-site requests in current browsers; a JSON content type (which a cross-site form cannot
// send without a CORS preflight, which this server never grants) and a matching Origin back it up.
Status CheckSameOrigin(const httplib::Request& req) {
  const std::string type = req.get_header_value("Content-Type");
  if (type.rfind("application/json", 0) != 0) {
    return Status::InvalidArgument("Content-Type must be application/json");
  }
  const std::string origin = req.get_header_value("Origin");
  if (!origin.empty()) {
    const std::string host = req.get_header_value("Host");
    if (origin != "http://" + host && origin != "https://" + host) {
      return Status(StatusCode::kPermissionDenied, "cross-origin request refused (Origin " + origin + ")");
    }
  }
  return Status::Ok();
}

}  // namespace

struct WebServer::Impl {
  WebOptions options;
  std::unique_ptr<httplib::Server> http;
  std::thread thread;
  int port = 0;
  std::unique_ptr<grpc::GenericStub> stub;
  const pb::ServiceDescriptor* service = nullptr;

  // Rendered rasters by (map, tile, version, content hash): an LRU bounded in bytes.
  std::mutex cache_mu;
  std::list<std::pair<std::string, std::shared_ptr<const std::string>>> lru;  // Guarded by cache_mu
  std::unordered_map<std::string, decltype(lru)::iterator> index;             // Guarded by cache_mu
  uint64_t cache_bytes = 0;                                                   // Guarded by cache_mu

  std::string Token(const httplib::Request& req) const {
    const std::string auth = req.get_header_value("Authorization");
    if (!auth.empty()) {
      auto t = BearerToken(auth);
      return t.ok() ? *t : std::string();
    }
    return CookieValue(req, kCookie);
  }

  // One call of this server's MapService with the caller's token.
  grpc::Status Call(const httplib::Request& req, const pb::MethodDescriptor* m, const pb::Message& request,
                    pb::Message* response, std::string* request_id = nullptr) {
    grpc::ClientContext cctx;
    const std::string token = Token(req);
    if (!token.empty()) cctx.AddMetadata("authorization", "Bearer " + token);
    cctx.AddMetadata("x-hdmap-http-peer", req.remote_addr + ":" + std::to_string(req.remote_port));
    const std::string rid = req.get_header_value("X-Request-Id");
    if (!rid.empty()) cctx.AddMetadata("x-request-id", rid);
    cctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
    const std::string bytes = request.SerializeAsString();
    grpc::Slice slice(bytes);
    grpc::ByteBuffer in(&slice, 1), out;
    std::promise<grpc::Status> done;
    stub->UnaryCall(&cctx, "/" + std::string(kService) + "/" + m->name(), grpc::StubOptions(), &in, &out,
                    [&done](grpc::Status s) { done.set_value(std::move(s)); });
    grpc::Status s = done.get_future().get();
    if (request_id) {
      const auto& md = cctx.GetServerInitialMetadata();
      if (auto it = md.find("x-request-id"); it != md.end())
        *request_id = std::string(it->second.data(), it->second.size());
    }
    if (!s.ok()) return s;
    std::vector<grpc::Slice> slices;
    if (!out.Dump(&slices).ok()) return grpc::Status(grpc::StatusCode::INTERNAL, "cannot read the reply");
    std::string reply;
    for (const auto& sl : slices) reply.append(reinterpret_cast<const char*>(sl.begin()), sl.size());
    if (!response->ParseFromString(reply)) return grpc::Status(grpc::StatusCode::INTERNAL, "cannot parse the reply");
    return s;
  }

  template <typename Resp>
  grpc::Status CallTyped(const httplib::Request& req, const char* method, const pb::Message& request, Resp* response) {
    return Call(req, service->FindMethodByName(method), request, response);
  }

  // POST /api/v1/<Method>: proto3 JSON in, proto3 JSON out.
  void Api(const httplib::Request& req, httplib::Response& res) {
    if (Status s = CheckSameOrigin(req); !s.ok()) return SendError(res, s);
    const std::string name = req.matches[1];
    const pb::MethodDescriptor* m = service->FindMethodByName(name);
    if (!m) return SendError(res, grpc::StatusCode::NOT_FOUND, "no method " + name + " in " + kService);
    if (m->client_streaming() || m->server_streaming()) {
      return SendError(res, grpc::StatusCode::UNIMPLEMENTED, name + " is a streaming method: use the gRPC port");
    }
    const pb::Message* proto_in = pb::MessageFactory::generated_factory()->GetPrototype(m->input_type());
    const pb::Message* proto_out = pb::MessageFactory::generated_factory()->GetPrototype(m->output_type());
    std::unique_ptr<pb::Message> request(proto_in->New()), response(proto_out->New());
    if (!req.body.empty()) {
      pb::util::JsonParseOptions po;
      po.ignore_unknown_fields = false;
      const auto parsed = pb::util::JsonStringToMessage(req.body, request.get(), po);
      if (!parsed.ok()) {
        return SendError(
            res, grpc::StatusCode::INVALID_ARGUMENT,
            "body is not a " + m->input_type()->full_name() + " in JSON: " + std::string(parsed.message()));
      }
    }
    std::string request_id;
    const grpc::Status s = Call(req, m, *request, response.get(), &request_id);
    if (!request_id.empty()) res.set_header("X-Request-Id", request_id);
    if (!s.ok()) return SendError(res, s);
    std::string out;
    (void)pb::util::MessageToJsonString(*response, &out, PrintOptions());
    res.set_content(out, "application/json");
  }

  std::shared_ptr<const std::string> CacheGet(const std::string& key) {
    std::lock_guard<std::mutex> lock(cache_mu);
    auto it = index.find(key);
    if (it == index.end()) return nullptr;
    lru.splice(lru.begin(), lru, it->second);
    return it->second->second;
  }
  void CachePut(const std::string& key, std::shared_ptr<const std::string> png) {
    if (options.http.raster_cache_bytes == 0 || png->size() > options.http.raster_cache_bytes) return;
    std::lock_guard<std::mutex> lock(cache_mu);
    if (index.count(key)) return;
    lru.emplace_front(key, png);
    index[key] = lru.begin();
    cache_bytes += png->size();
    while (cache_bytes > options.http.raster_cache_bytes) {
      cache_bytes -= lru.back().second->size();
      index.erase(lru.back().first);
      lru.pop_back();
    }
  }

  // GET /api/v1/maps/M/tiles/IX/IY/raster.png?version=V (0 or absent: latest).
  void Raster(const httplib::Request& req, httplib::Response& res) {
    v1::GetTileRequest gt;
    gt.set_map_id(req.matches[1]);
    try {
      gt.mutable_key()->set_ix(std::stoi(req.matches[2]));
      gt.mutable_key()->set_iy(std::stoi(req.matches[3]));
      if (req.has_param("version")) gt.set_version(std::stoull(req.get_param_value("version")));
    } catch (const std::exception&) {
      return SendError(res, grpc::StatusCode::INVALID_ARGUMENT, "tile key and version must be integers");
    }
    gt.set_profile(v1::TILE_PROFILE_COMPACT);
    v1::GetTileResponse tile;
    if (grpc::Status s = CallTyped(req, "GetTile", gt, &tile); !s.ok()) {
      return SendError(res, s);
    }
    const std::string key = gt.map_id() + "/" + tile.content_hash();
    std::shared_ptr<const std::string> png = CacheGet(key);
    if (!png) {
      auto decoded = codec::DecodeTile(tile.blob());
      if (!decoded.ok()) return SendError(res, decoded.status().WithContext("tile"));
      auto rendered = RenderTileRasterPng(decoded->tile);
      if (!rendered.ok()) return SendError(res, rendered.status());
      png = std::make_shared<const std::string>(std::move(*rendered));
      CachePut(key, png);
    }
    const std::string etag = "\"" + tile.content_hash() + "\"";
    res.set_header("ETag", etag);
    // A pinned version never changes; "latest" must be revalidated.
    res.set_header("Cache-Control", gt.version() != 0 ? "private, max-age=31536000, immutable" : "private, no-cache");
    if (req.get_header_value("If-None-Match") == etag) {
      res.status = 304;
      return;
    }
    res.set_content(*png, "image/png");
  }

  // GET /api/v1/maps/M/regions/R/evidence/IX/IY/raster.png: the drive points a region holds aside
  // in one tile (GetChangeReport with its evidence), rendered like the map's tiles.
  void EvidenceRaster(const httplib::Request& req, httplib::Response& res) {
    v1::GetChangeReportRequest gr;
    gr.set_map_id(req.matches[1]);
    gr.set_region_id(req.matches[2]);
    gr.set_include_evidence(true);
    gr.set_include_held_tiles(true);
    int ix = 0, iy = 0;
    try {
      ix = std::stoi(req.matches[3]);
      iy = std::stoi(req.matches[4]);
    } catch (const std::exception&) {
      return SendError(res, grpc::StatusCode::INVALID_ARGUMENT, "tile key must be integers");
    }
    v1::GetChangeReportResponse got;
    if (grpc::Status s = CallTyped(req, "GetChangeReport", gr, &got); !s.ok()) {
      return SendError(res, s);
    }
    const v1::HeldEvidenceTile* held = nullptr;
    for (const auto& t : got.evidence().held_tiles()) {
      if (t.key().ix() == ix && t.key().iy() == iy) held = &t;
    }
    if (!held) {
      return SendError(res, grpc::StatusCode::NOT_FOUND,
                       "region " + gr.region_id() + " holds no evidence in tile (" + std::to_string(ix) + ", " +
                           std::to_string(iy) + ")");
    }
    const std::string hash = std::to_string(std::hash<std::string>{}(held->exact_blob()));
    const std::string key = gr.map_id() + "/evidence/" + gr.region_id() + "/" + hash;
    std::shared_ptr<const std::string> png = CacheGet(key);
    if (!png) {
      auto decoded = codec::DecodeTile(held->exact_blob());
      if (!decoded.ok()) return SendError(res, decoded.status().WithContext("held tile"));
      auto rendered = RenderTileRasterPng(decoded->tile);
      if (!rendered.ok()) return SendError(res, rendered.status());
      png = std::make_shared<const std::string>(std::move(*rendered));
      CachePut(key, png);
    }
    const std::string etag = "\"" + hash + "\"";
    res.set_header("ETag", etag);
    res.set_header("Cache-Control", "private, no-cache");  // a later drive may add to the held evidence
    if (req.get_header_value("If-None-Match") == etag) {
      res.status = 304;
      return;
    }
    res.set_content(*png, "image/png");
  }

  Result<core::MapProjector> Projector(const httplib::Request& req, const std::string& map_id,
                                       v1::MapInfo* info = nullptr) {
    v1::GetMapInfoRequest gm;
    gm.set_map_id(map_id);
    v1::GetMapInfoResponse m;
    if (grpc::Status s = CallTyped(req, "GetMapInfo", gm, &m); !s.ok()) {
      return FromGrpc(s);
    }
    if (info) *info = m.map();
    HDMAP_ASSIGN_OR_RETURN(core::ProjectorInfo pi, ProjectionFromProto(m.map().projection(), "projection"));
    return core::MapProjector::Create(pi);
  }

  // GET /api/v1/maps/M/geo?x=&y=[&z=]
  void Geo(const httplib::Request& req, httplib::Response& res) {
    double x = 0, y = 0, z = 0;
    try {
      x = std::stod(req.get_param_value("x"));
      y = std::stod(req.get_param_value("y"));
      if (req.has_param("z")) z = std::stod(req.get_param_value("z"));
    } catch (const std::exception&) {
      return SendError(res, grpc::StatusCode::INVALID_ARGUMENT, "x and y (map frame, m) are required numbers");
    }
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) {
      return SendError(res, grpc::StatusCode::INVALID_ARGUMENT, "x, y and z must be finite");
    }
    auto projector = Projector(req, req.matches[1]);
    if (!projector.ok()) return SendError(res, projector.status());
    auto g = projector->Reverse(core::Vec3(x, y, z));
    if (!g.ok()) return SendError(res, g.status());
    res.set_content(json{{"lat_deg", g->lat_deg}, {"lon_deg", g->lon_deg}, {"height_m", g->height_m}}.dump(),
                    "application/json");
  }

  // GET /api/v1/maps/M/regions.geojson?<ListChangeReportsRequest fields as query parameters>
  void GeoJson(const httplib::Request& req, httplib::Response& res) {
    json filter = json::object();
    for (const auto& [k, v] : req.params) filter[k] = v;
    filter["map_id"] = std::string(req.matches[1]);
    filter.erase("page_token");
    filter.erase("page_size");
    filter.erase("limit");
    v1::ListChangeReportsRequest lc;
    pb::util::JsonParseOptions po;
    const auto parsed = pb::util::JsonStringToMessage(filter.dump(), &lc, po);
    if (!parsed.ok()) {
      return SendError(res, grpc::StatusCode::INVALID_ARGUMENT, "bad filter: " + std::string(parsed.message()));
    }
    auto projector = Projector(req, lc.map_id());
    if (!projector.ok()) return SendError(res, projector.status());
    json features = json::array();
    lc.set_page_size(1000);
    for (int page = 0; page < 1000; ++page) {  // at most 10^6 regions
      v1::ListChangeReportsResponse lr;
      if (grpc::Status s = CallTyped(req, "ListChangeReports", lc, &lr); !s.ok()) {
        return SendError(res, s);
      }
      for (const auto& r : lr.regions()) {
        json ring = json::array();
        const double xs[] = {r.bbox_min().x(), r.bbox_max().x(), r.bbox_max().x(), r.bbox_min().x(), r.bbox_min().x()};
        const double ys[] = {r.bbox_min().y(), r.bbox_min().y(), r.bbox_max().y(), r.bbox_max().y(), r.bbox_min().y()};
        for (int i = 0; i < 5; ++i) {  // counter-clockwise, as RFC 7946 asks of exterior rings
          auto g = projector->Reverse(core::Vec3(xs[i], ys[i], r.bbox_min().z()));
          if (!g.ok()) return SendError(res, g.status().WithContext("region " + r.region_id()));
          ring.push_back(json::array({std::round(g->lon_deg * 1e8) / 1e8, std::round(g->lat_deg * 1e8) / 1e8}));
        }
        std::string props;
        (void)pb::util::MessageToJsonString(r, &props, PrintOptions());
        json p = json::parse(props);
        p.erase("tiles");
        features.push_back({{"type", "Feature"},
                            {"id", r.region_id()},
                            {"geometry", {{"type", "Polygon"}, {"coordinates", json::array({ring})}}},
                            {"properties", p}});
      }
      if (lr.next_page_token().empty()) break;
      lc.set_page_token(lr.next_page_token());
    }
    json fc = {{"type", "FeatureCollection"}, {"features", features}};
    res.set_header("Content-Disposition", "attachment; filename=\"" + lc.map_id() + "-regions.geojson\"");
    res.set_content(fc.dump(), "application/geo+json");
  }

  void Session(const httplib::Request& req, httplib::Response& res) {
    if (!options.auth_enabled) {
      res.set_content(json{{"name", "anonymous"}, {"role", "admin"}, {"auth", false}}.dump(), "application/json");
      return;
    }
    const std::string token = Token(req);
    if (token.empty()) return SendError(res, grpc::StatusCode::UNAUTHENTICATED, "not signed in");
    auto p = options.authenticate(token);
    if (!p.ok()) return SendError(res, p.status());
    res.set_content(json{{"name", p->name}, {"role", RoleName(p->role)}, {"auth", true}}.dump(), "application/json");
  }

  std::string CookieAttributes() const {
    return std::string("; Path=/; HttpOnly; SameSite=Strict") + (options.cert_file.empty() ? "" : "; Secure");
  }

  void Login(const httplib::Request& req, httplib::Response& res) {
    if (Status s = CheckSameOrigin(req); !s.ok()) return SendError(res, s);
    json body = json::parse(req.body, nullptr, false);
    if (!body.is_object() || !body.contains("token") || !body["token"].is_string() ||
        body["token"].get<std::string>().empty()) {
      return SendError(res, grpc::StatusCode::INVALID_ARGUMENT, "body must be {\"token\": \"...\"}");
    }
    const std::string token = body["token"];
    if (!options.auth_enabled) return Session(req, res);
    auto p = options.authenticate(token);
    if (!p.ok()) return SendError(res, p.status());
    if (p->role == Role::kVehicle) {
      return SendError(res, grpc::StatusCode::PERMISSION_DENIED, "a vehicle token cannot sign in to the review page");
    }
    res.set_header("Set-Cookie", std::string(kCookie) + "=" + token + CookieAttributes() +
                                     "; Max-Age=" + std::to_string(options.http.session_max_age_s));
    res.set_content(json{{"name", p->name}, {"role", RoleName(p->role)}, {"auth", true}}.dump(), "application/json");
  }

  void Logout(const httplib::Request& req, httplib::Response& res) {
    if (Status s = CheckSameOrigin(req); !s.ok()) return SendError(res, s);
    res.set_header("Set-Cookie", std::string(kCookie) + "=" + CookieAttributes() + "; Max-Age=0");
    res.set_content("{}", "application/json");
  }

  void Asset(const std::string& name, const httplib::Request& req, httplib::Response& res) {
    for (size_t i = 0; i < kNumWebAssets; ++i) {
      const WebAsset& a = kWebAssets[i];
      if (a.name != name) continue;
      const std::string etag = "\"" + std::to_string(std::hash<std::string_view>{}(a.body)) + "\"";
      res.set_header("ETag", etag);
      res.set_header("Cache-Control", "no-cache");
      if (req.get_header_value("If-None-Match") == etag) {
        res.status = 304;
        return;
      }
      res.set_content(std::string(a.body), std::string(a.content_type).c_str());
      return;
    }
    SendError(res, grpc::StatusCode::NOT_FOUND, "no such file: " + name);
  }

  void Routes() {
    httplib::Server& s = *http;
    s.set_payload_max_length(1 << 20);
    // SO_REUSEADDR only: cpp-httplib's default adds SO_REUSEPORT, which lets a second hdmapd bind
    // the same port and silently share its connections.
    s.set_socket_options([](int sock) {
      int yes = 1;
      ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    });
    s.set_post_routing_handler([](const httplib::Request&, httplib::Response& res) {
      res.set_header("X-Content-Type-Options", "nosniff");
      res.set_header("X-Frame-Options", "DENY");
      res.set_header("Referrer-Policy", "no-referrer");
      res.set_header(
          "Content-Security-Policy",
          "default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; frame-ancestors 'none'");
    });
    s.Get("/", [this](const httplib::Request& q, httplib::Response& r) { Asset("index.html", q, r); });
    s.Get(R"(/static/([A-Za-z0-9_.-]+))",
          [this](const httplib::Request& q, httplib::Response& r) { Asset(q.matches[1], q, r); });
    s.Get("/api/session", [this](const httplib::Request& q, httplib::Response& r) { Session(q, r); });
    s.Post("/api/login", [this](const httplib::Request& q, httplib::Response& r) { Login(q, r); });
    s.Post("/api/logout", [this](const httplib::Request& q, httplib::Response& r) { Logout(q, r); });
    s.Post(R"(/api/v1/([A-Za-z]+))", [this](const httplib::Request& q, httplib::Response& r) { Api(q, r); });
    s.Get(R"(/api/v1/maps/([A-Za-z0-9_.-]+)/tiles/(-?\d+)/(-?\d+)/raster\.png)",
          [this](const httplib::Request& q, httplib::Response& r) { Raster(q, r); });
    s.Get(R"(/api/v1/maps/([A-Za-z0-9_.-]+)/regions/([^/]+)/evidence/(-?\d+)/(-?\d+)/raster\.png)",
          [this](const httplib::Request& q, httplib::Response& r) { EvidenceRaster(q, r); });
    s.Get(R"(/api/v1/maps/([A-Za-z0-9_.-]+)/regions\.geojson)",
          [this](const httplib::Request& q, httplib::Response& r) { GeoJson(q, r); });
    s.Get(R"(/api/v1/maps/([A-Za-z0-9_.-]+)/geo)",
          [this](const httplib::Request& q, httplib::Response& r) { Geo(q, r); });
    s.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
      std::string what = "unexpected error";
      try {
        if (ep) std::rethrow_exception(ep);
      } catch (const std::exception& e) {
        what = e.what();
      } catch (...) {
      }
      SendError(res, grpc::StatusCode::INTERNAL, what);
    });
  }
};

Result<std::unique_ptr<WebServer>> WebServer::Start(WebOptions options) {
  HDMAP_ASSIGN_OR_RETURN(auto host_port, ParseListen(options.http.listen, "http.listen"));
  const auto& [host, port] = host_port;
  if (!options.channel) return Status::InvalidArgument("web server: no channel to the service");
  auto impl = std::make_unique<Impl>();
  impl->service = pb::DescriptorPool::generated_pool()->FindServiceByName(kService);
  if (!impl->service) return Status::Internal("hdmap.v1.MapService is not linked in");
  impl->stub = std::make_unique<grpc::GenericStub>(options.channel);
  if (!options.cert_file.empty()) {
    auto ssl = std::make_unique<httplib::SSLServer>(options.cert_file.c_str(), options.key_file.c_str());
    if (!ssl->is_valid()) return Status::InvalidArgument("http: cannot use tls.cert_file / tls.key_file for HTTPS");
    impl->http = std::move(ssl);
  } else {
    impl->http = std::make_unique<httplib::Server>();
  }
  impl->options = std::move(options);
  impl->Routes();
  impl->port = port == 0 ? impl->http->bind_to_any_port(host) : (impl->http->bind_to_port(host, port) ? port : -1);
  if (impl->port <= 0) return Status::Unavailable("http.listen: cannot bind " + impl->options.http.listen);
  Impl* raw = impl.get();
  impl->thread = std::thread([raw] { raw->http->listen_after_bind(); });
  return std::unique_ptr<WebServer>(new WebServer(std::move(impl)));
}

WebServer::WebServer(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
WebServer::~WebServer() { Stop(); }
int WebServer::port() const { return impl_->port; }

void WebServer::Stop() {
  if (!impl_ || !impl_->thread.joinable()) return;
  impl_->http->stop();
  impl_->thread.join();
}

}  // namespace hdmap::server
