// The review page's HTTP port end to end: a real server with http.listen on 127.0.0.1:0 over the
// real embedded store, called over real HTTP (cpp-httplib's client). The JSON API is the gRPC
// service behind the same tokens and roles; login makes an HttpOnly same-site cookie; tile rasters
// are real PNGs of real tiles; GeoJSON is WGS84 through the map's projector.
#include <gtest/gtest.h>

#include <gdal.h>
#include <ogr_api.h>
#include <ogr_srs_api.h>
#include <sys/wait.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include <google/protobuf/descriptor.h>
#include "hdmap/codec/tile_codec.hpp"
#include "hdmap/server/auth.hpp"
#include "hdmap/v1/map_service.pb.h"
#include "service_fixtures.hpp"
#include "service_test_fixture.hpp"
#include "tile_raster.hpp"  // server/src

// Last: it pulls in <resolv.h>, whose _res macro breaks Eigen headers included after it.
#include <httplib.h>

namespace {

using json = nlohmann::json;
namespace t = hdmap::testing;
namespace v1 = hdmap::v1;

class WebTest : public service_test::ServiceTest {
 protected:
  void SetUp() override {
    Start([](hdmap::server::ServerConfig& c) { c.http.listen = "127.0.0.1:0"; });
    ASSERT_GT(server_->http_port(), 0);
    http_ = std::make_unique<httplib::Client>("127.0.0.1", server_->http_port());
    http_->set_read_timeout(10, 0);
  }

  void SeedCity() {
    base_ = CreateCityWithBase();
    job_id_ = UploadedJob();
    ASSERT_FALSE(job_id_.empty());
    ASSERT_GT(CommitJobWithTwoRegions(job_id_, base_), 1u);
  }

  // POST /api/v1/<method> with a bearer token ("" = none); returns (status, body).
  std::pair<int, json> Rpc(const std::string& method, const json& body, const std::string& token,
                           httplib::Headers headers = {}) {
    if (!token.empty()) headers.emplace("Authorization", "Bearer " + token);
    auto res = http_->Post(("/api/v1/" + method).c_str(), headers, body.dump(), "application/json");
    if (!res) return {0, json()};
    return {res->status, json::parse(res->body, nullptr, false)};
  }

  std::map<hdmap::core::TileKey, hdmap::core::Tile> base_;
  std::string job_id_;
  std::unique_ptr<httplib::Client> http_;
};

TEST_F(WebTest, ServesThePageItsAssetsAndSafeHeaders) {
  auto page = http_->Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("<title>hdmap review</title>"), std::string::npos);
  EXPECT_EQ(page->get_header_value("Content-Type"), "text/html; charset=utf-8");
  EXPECT_EQ(page->get_header_value("X-Frame-Options"), "DENY");
  EXPECT_NE(page->get_header_value("Content-Security-Policy").find("default-src 'self'"), std::string::npos);
  for (const char* f : {"/static/app.js", "/static/app.css", "/static/leaflet.js", "/static/leaflet.css"}) {
    auto a = http_->Get(f);
    ASSERT_TRUE(a) << f;
    EXPECT_EQ(a->status, 200) << f;
    EXPECT_GT(a->body.size(), 1000u) << f;
    const std::string etag = a->get_header_value("ETag");
    ASSERT_FALSE(etag.empty()) << f;
    auto again = http_->Get(f, {{"If-None-Match", etag}});
    ASSERT_TRUE(again);
    EXPECT_EQ(again->status, 304) << f;
  }
  EXPECT_NE(http_->Get("/static/leaflet.js")->body.find("Leaflet"), std::string::npos);
  auto missing = http_->Get("/static/nope.js");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
  EXPECT_EQ(http_->Get("/static/..%2Fetc%2Fpasswd")->status, 404);
}

TEST_F(WebTest, TheJsonApiIsTheGrpcServiceWithItsTokensRolesAndCodes) {
  SeedCity();
  const json list = {{"map_id", "city"}};
  auto [anon_code, anon] = Rpc("ListChangeReports", list, "");
  EXPECT_EQ(anon_code, 401);
  EXPECT_EQ(anon["code"], "UNAUTHENTICATED");
  auto [bad_code, bad] = Rpc("ListChangeReports", list, "not-a-token");
  EXPECT_EQ(bad_code, 401);

  auto [code, regions] = Rpc("ListChangeReports", list, t::kReaderToken);
  ASSERT_EQ(code, 200) << regions.dump();
  ASSERT_EQ(regions["regions"].size(), 2u);
  EXPECT_EQ(regions["next_page_token"], "");
  json added;
  for (const auto& r : regions["regions"]) {
    if (r["region_id"] == "r-added") added = r;
  }
  EXPECT_EQ(added["type"], "CHANGE_ADDED");
  EXPECT_EQ(added["state"], "REGION_CONFIRMED");
  EXPECT_EQ(added["review"], "REVIEW_PENDING");
  EXPECT_DOUBLE_EQ(added["bbox_min"]["x"].get<double>(), 40.0);
  EXPECT_EQ(added["job_ids"][0], job_id_);

  // Filters are the request's fields, enums by name.
  auto [f_code, filtered] = Rpc("ListChangeReports", {{"map_id", "city"}, {"type", "CHANGE_REMOVED"}}, t::kReaderToken);
  ASSERT_EQ(f_code, 200);
  ASSERT_EQ(filtered["regions"].size(), 1u);
  EXPECT_EQ(filtered["regions"][0]["region_id"], "r-removed");

  const json accept = {
      {"map_id", "city"}, {"region_id", "r-added"}, {"decision", "REVIEW_ACCEPT"}, {"comment", "on site"}};
  auto [r_code, r_body] = Rpc("ReviewChange", accept, t::kReaderToken);
  EXPECT_EQ(r_code, 403) << "a reader looks, does not review";
  EXPECT_EQ(r_body["code"], "PERMISSION_DENIED");
  auto [v_code, v_body] = Rpc("ListChangeReports", list, t::kVehicleToken);
  EXPECT_EQ(v_code, 403);

  auto [e_code, reviewed] = Rpc("ReviewChange", accept, t::kEngineerToken);
  ASSERT_EQ(e_code, 200) << reviewed.dump();
  EXPECT_EQ(reviewed["region"]["review"], "REVIEW_ACCEPTED");
  EXPECT_EQ(reviewed["region"]["reviewer"], "alice");
  EXPECT_EQ(reviewed["region"]["review_comment"], "on site");
  EXPECT_EQ(reviewed["apply_pending"], true);
  // ... and it is the store's: the gRPC client sees it.
  v1::GetChangeReportRequest gr;
  gr.set_map_id("city");
  gr.set_region_id("r-added");
  EXPECT_EQ(engineer_->GetChangeReport(gr)->region().review(), v1::REVIEW_ACCEPTED);
  auto [again_code, again] = Rpc("ReviewChange", accept, t::kEngineerToken);
  EXPECT_EQ(again_code, 400);
  EXPECT_EQ(again["code"], "FAILED_PRECONDITION");

  // A region's evidence: regions stored without a worker payload have none; held tiles need it.
  auto [ev_code, ev] = Rpc("GetChangeReport",
                           {{"map_id", "city"}, {"region_id", "r-added"}, {"include_evidence", true}}, t::kReaderToken);
  ASSERT_EQ(ev_code, 200) << ev.dump();
  EXPECT_DOUBLE_EQ(ev["evidence"]["cell_size_m"].get<double>(), 0.5);
  EXPECT_TRUE(ev["evidence"]["cells"].empty());
  auto [h_code, h] = Rpc("GetChangeReport",
                         {{"map_id", "city"}, {"region_id", "r-added"}, {"include_held_tiles", true}}, t::kReaderToken);
  EXPECT_EQ(h_code, 400) << h.dump();
  auto no_held = http_->Get("/api/v1/maps/city/regions/r-added/evidence/1/0/raster.png",
                            {{"Authorization", "Bearer " + t::kReaderToken}});
  ASSERT_TRUE(no_held);
  EXPECT_EQ(no_held->status, 404);

  auto [nf_code, nf] = Rpc("GetMapInfo", {{"map_id", "nowhere"}}, t::kReaderToken);
  EXPECT_EQ(nf_code, 404);
  EXPECT_EQ(nf["code"], "NOT_FOUND");
  EXPECT_NE(nf["message"].get<std::string>().find("nowhere"), std::string::npos);
  // The service's error detail comes along: why, which field, which resource.
  EXPECT_EQ(nf["reason"], "MAP_NOT_FOUND");
  EXPECT_EQ(nf["field"], "map_id");
  EXPECT_EQ(nf["resource"], (json{{"type", "map"}, {"name", "nowhere"}}));
  auto [c_code, c] = Rpc("ListChangeReports", {{"map_id", "city"}, {"min_confidence", 2}}, t::kReaderToken);
  EXPECT_EQ(c_code, 400);
  EXPECT_EQ(c["field"], "min_confidence") << c.dump();
  EXPECT_EQ(c["reason"], "INVALID_ARGUMENT");
  EXPECT_EQ(anon["reason"], "TOKEN_MISSING");
  EXPECT_EQ(bad["reason"], "TOKEN_UNKNOWN");
  EXPECT_EQ(r_body["reason"], "ROLE_DENIED");
  EXPECT_EQ(again["reason"], "FAILED_PRECONDITION");
  auto [u_code, u] = Rpc("ListChangeReports", {{"map_id", "city"}, {"colour", "red"}}, t::kReaderToken);
  EXPECT_EQ(u_code, 400) << "unknown fields are refused";
  EXPECT_EQ(u["code"], "INVALID_ARGUMENT");
  auto [e2_code, e2] = Rpc("ListChangeReports", {{"map_id", "city"}, {"type", "CHANGE_PURPLE"}}, t::kReaderToken);
  EXPECT_EQ(e2_code, 400);
  auto [m_code, m] = Rpc("DropEverything", json::object(), t::kAdminToken);
  EXPECT_EQ(m_code, 404);
  auto [s_code, s] = Rpc("WatchJob", {{"job_id", job_id_}}, t::kAdminToken);
  EXPECT_EQ(s_code, 501) << "streaming methods stay on the gRPC port";
  auto not_json = http_->Post("/api/v1/ListChangeReports", {{"Authorization", "Bearer " + t::kReaderToken}},
                              "map_id=city", "application/x-www-form-urlencoded");
  ASSERT_TRUE(not_json);
  EXPECT_EQ(not_json->status, 400) << "a cross-site form cannot post here";
  auto [o_code, o] = Rpc("ListChangeReports", list, t::kReaderToken, {{"Origin", "https://evil.example"}});
  EXPECT_EQ(o_code, 403);
  auto broken = http_->Post("/api/v1/ListChangeReports", {{"Authorization", "Bearer " + t::kReaderToken}},
                            "{\"map_id\": ", "application/json");
  ASSERT_TRUE(broken);
  EXPECT_EQ(broken->status, 400);
  EXPECT_NE(broken->body.find("INVALID_ARGUMENT"), std::string::npos);
}

TEST_F(WebTest, LoginMakesAnHttpOnlySameSiteCookieThatAuthenticates) {
  SeedCity();
  auto no_session = http_->Get("/api/session");
  ASSERT_TRUE(no_session);
  EXPECT_EQ(no_session->status, 401);
  auto vehicle = http_->Post("/api/login", json{{"token", t::kVehicleToken}}.dump(), "application/json");
  ASSERT_TRUE(vehicle);
  EXPECT_EQ(vehicle->status, 403);
  EXPECT_FALSE(vehicle->has_header("Set-Cookie"));
  auto wrong = http_->Post("/api/login", json{{"token", "guess"}}.dump(), "application/json");
  ASSERT_TRUE(wrong);
  EXPECT_EQ(wrong->status, 401);
  auto form = http_->Post("/api/login", "token=" + t::kEngineerToken, "application/x-www-form-urlencoded");
  ASSERT_TRUE(form);
  EXPECT_EQ(form->status, 400);

  auto ok = http_->Post("/api/login", json{{"token", t::kEngineerToken}}.dump(), "application/json");
  ASSERT_TRUE(ok);
  ASSERT_EQ(ok->status, 200) << ok->body;
  const std::string cookie = ok->get_header_value("Set-Cookie");
  EXPECT_NE(cookie.find("HttpOnly"), std::string::npos) << cookie;
  EXPECT_NE(cookie.find("SameSite=Strict"), std::string::npos) << cookie;
  EXPECT_NE(cookie.find("Max-Age=43200"), std::string::npos) << cookie;
  EXPECT_EQ(cookie.find("Secure"), std::string::npos) << "plain HTTP here";
  EXPECT_EQ(json::parse(ok->body)["role"], "engineer");
  const std::string pair = cookie.substr(0, cookie.find(';'));
  const httplib::Headers with_cookie = {{"Cookie", "theme=dark; " + pair}};
  auto session = http_->Get("/api/session", with_cookie);
  ASSERT_TRUE(session);
  ASSERT_EQ(session->status, 200);
  EXPECT_EQ(json::parse(session->body)["name"], "alice");
  auto listed =
      http_->Post("/api/v1/ListChangeReports", with_cookie, json{{"map_id", "city"}}.dump(), "application/json");
  ASSERT_TRUE(listed);
  EXPECT_EQ(listed->status, 200);
  EXPECT_EQ(json::parse(listed->body)["regions"].size(), 2u);

  auto out = http_->Post("/api/logout", with_cookie, "{}", "application/json");
  ASSERT_TRUE(out);
  EXPECT_EQ(out->status, 200);
  EXPECT_NE(out->get_header_value("Set-Cookie").find("Max-Age=0"), std::string::npos);
}

TEST_F(WebTest, TileRastersAreCachedPngsAndRegionsExportAsWgs84GeoJson) {
  SeedCity();
  const httplib::Headers reader = {{"Authorization", "Bearer " + t::kReaderToken}};
  EXPECT_EQ(http_->Get("/api/v1/maps/city/tiles/1/0/raster.png?version=1")->status, 401);
  auto png = http_->Get("/api/v1/maps/city/tiles/1/0/raster.png?version=2", reader);
  ASSERT_TRUE(png);
  ASSERT_EQ(png->status, 200) << png->body;
  EXPECT_EQ(png->get_header_value("Content-Type"), "image/png");
  EXPECT_EQ(png->body.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  EXPECT_NE(png->get_header_value("Cache-Control").find("immutable"), std::string::npos);
  const std::string etag = png->get_header_value("ETag");
  httplib::Headers cond = reader;
  cond.emplace("If-None-Match", etag);
  EXPECT_EQ(http_->Get("/api/v1/maps/city/tiles/1/0/raster.png?version=2", cond)->status, 304);
  auto older = http_->Get("/api/v1/maps/city/tiles/1/0/raster.png?version=1", reader);
  ASSERT_TRUE(older);
  EXPECT_EQ(older->status, 200);
  EXPECT_NE(older->body, png->body) << "the job changed tile (1, 0)";
  EXPECT_EQ(http_->Get("/api/v1/maps/city/tiles/7/7/raster.png", reader)->status, 404);
  EXPECT_EQ(http_->Get("/api/v1/maps/city/tiles/1/0/raster.png?version=x", reader)->status, 400);

  auto geo = http_->Get("/api/v1/maps/city/geo?x=0&y=0", reader);
  ASSERT_TRUE(geo);
  ASSERT_EQ(geo->status, 200) << geo->body;
  EXPECT_NEAR(json::parse(geo->body)["lat_deg"].get<double>(), 35.6812, 1e-6);
  EXPECT_NEAR(json::parse(geo->body)["lon_deg"].get<double>(), 139.7671, 1e-6);
  EXPECT_EQ(http_->Get("/api/v1/maps/city/geo?x=nan&y=0", reader)->status, 400);

  auto all = http_->Get("/api/v1/maps/city/regions.geojson", reader);
  ASSERT_TRUE(all);
  ASSERT_EQ(all->status, 200) << all->body;
  EXPECT_EQ(all->get_header_value("Content-Type"), "application/geo+json");
  const json fc = json::parse(all->body);
  EXPECT_EQ(fc["type"], "FeatureCollection");
  ASSERT_EQ(fc["features"].size(), 2u);
  for (const auto& f : fc["features"]) {
    EXPECT_EQ(f["geometry"]["type"], "Polygon");
    const auto& ring = f["geometry"]["coordinates"][0];
    ASSERT_EQ(ring.size(), 5u);
    EXPECT_EQ(ring[0], ring[4]) << "a closed ring";
    double area2 = 0;  // shoelace: positive = counter-clockwise (RFC 7946)
    for (size_t i = 0; i + 1 < ring.size(); ++i) {
      area2 += ring[i][0].get<double>() * ring[i + 1][1].get<double>() -
               ring[i + 1][0].get<double>() * ring[i][1].get<double>();
    }
    EXPECT_GT(area2, 0.0);
    EXPECT_NEAR(ring[0][0].get<double>(), 139.7671, 0.01) << "[lon, lat] order";
    EXPECT_NEAR(ring[0][1].get<double>(), 35.6812, 0.01);
    EXPECT_TRUE(f["properties"].contains("confidence"));
  }
  auto added = http_->Get("/api/v1/maps/city/regions.geojson?type=CHANGE_ADDED&min_confidence=0.8", reader);
  ASSERT_TRUE(added);
  ASSERT_EQ(added->status, 200);
  ASSERT_EQ(json::parse(added->body)["features"].size(), 1u);
  EXPECT_EQ(json::parse(added->body)["features"][0]["id"], "r-added");
  EXPECT_EQ(http_->Get("/api/v1/maps/city/regions.geojson?type=CHANGE_PURPLE", reader)->status, 400);
  EXPECT_EQ(http_->Get("/api/v1/maps/nowhere/regions.geojson", reader)->status, 404);
}

// Every route for every caller: the JSON API's methods follow the gRPC role matrix
// (server/src/auth.cpp, docs/api.md) because they are the gRPC calls; the other routes follow the
// RPC they make. No token: 401, a role without the right: 403, otherwise neither.
TEST_F(WebTest, EveryRouteForEveryRoleFollowsTheRoleMatrix) {
  SeedCity();
  using hdmap::server::Role;
  using RpcId = hdmap::server::Rpc;
  const std::vector<std::pair<std::string, std::optional<Role>>> callers = {{"", std::nullopt},
                                                                            {t::kVehicleToken, Role::kVehicle},
                                                                            {t::kReaderToken, Role::kReader},
                                                                            {t::kEngineerToken, Role::kEngineer},
                                                                            {t::kAdminToken, Role::kAdmin}};
  auto rpc_of = [](const std::string& name) -> std::optional<RpcId> {
    for (int i = 0; i < hdmap::server::kNumRpcs; ++i) {
      if (name == hdmap::server::RpcName(static_cast<RpcId>(i))) return static_cast<RpcId>(i);
    }
    return std::nullopt;
  };
  auto expect_role = [&](int status, const std::optional<Role>& role, std::optional<RpcId> rpc,
                         const std::string& what) {
    if (!role) {
      EXPECT_EQ(status, 401) << what << " without a token";
    } else if (!hdmap::server::RoleAllows(*role, *rpc)) {
      EXPECT_EQ(status, 403) << what << " as " << hdmap::server::RoleName(*role);
    } else {
      EXPECT_NE(status, 401) << what << " as " << hdmap::server::RoleName(*role);
      EXPECT_NE(status, 403) << what << " as " << hdmap::server::RoleName(*role);
      EXPECT_NE(status, 0) << what;
    }
  };
  const auto* service = google::protobuf::DescriptorPool::generated_pool()->FindServiceByName("hdmap.v1.MapService");
  ASSERT_NE(service, nullptr);
  int unary = 0;
  for (int m = 0; m < service->method_count(); ++m) {
    const auto* method = service->method(m);
    for (const auto& [token, role] : callers) {
      const auto [status, body] = Rpc(method->name(), json::object(), token);
      if (method->client_streaming() || method->server_streaming()) {
        EXPECT_EQ(status, 501) << method->name();
        continue;
      }
      if (method->name() == "GetServerInfo") {  // needs no token
        EXPECT_EQ(status, 200) << body.dump();
        continue;
      }
      const auto rpc = rpc_of(method->name());
      ASSERT_TRUE(rpc) << method->name() << " has no entry in the role matrix";
      expect_role(status, role, rpc, method->name());
      if (status == 400) {
        EXPECT_FALSE(body.value("message", "").empty()) << method->name() << ": a 400 names what is wrong";
      }
    }
    if (!method->client_streaming() && !method->server_streaming()) ++unary;
  }
  EXPECT_GE(unary, 14);
  for (const auto& [token, role] : callers) {
    httplib::Headers h;
    if (!token.empty()) h.emplace("Authorization", "Bearer " + token);
    expect_role(http_->Get("/api/v1/maps/city/tiles/0/0/raster.png", h)->status, role, RpcId::kGetTile, "raster");
    expect_role(http_->Get("/api/v1/maps/city/regions.geojson", h)->status, role, RpcId::kListChangeReports, "geojson");
    expect_role(http_->Get("/api/v1/maps/city/geo?x=1&y=2", h)->status, role, RpcId::kGetMapInfo, "geo");
    expect_role(http_->Get("/api/v1/maps/city/regions/r-added/evidence/1/0/raster.png", h)->status, role,
                RpcId::kGetChangeReport, "evidence raster");
    EXPECT_EQ(http_->Get("/api/session", h)->status, role ? 200 : 401);
    EXPECT_EQ(http_->Get("/", h)->status, 200) << "the page itself is public; its data is not";
  }
}

// The GeoJSON as QGIS reads it: through GDAL/OGR's GeoJSON driver (what QGIS uses), in WGS84,
// polygons with the region fields as attributes; and valid against the documented schema
// (tests/server/data/regions.geojson.schema.json, checked with python3-jsonschema).
TEST_F(WebTest, TheGeoJsonExportOpensInGdalAsWgs84PolygonsAndMatchesItsSchema) {
  SeedCity();
  auto res = http_->Get("/api/v1/maps/city/regions.geojson", {{"Authorization", "Bearer " + t::kReaderToken}});
  ASSERT_TRUE(res);
  ASSERT_EQ(res->status, 200);
  const std::string path = dir_.path() + "/regions.geojson";
  std::ofstream(path) << res->body;

  const std::string schema = std::string(HDMAP_SOURCE_DIR) + "/tests/server/data/regions.geojson.schema.json";
  const std::string cmd =
      "/usr/bin/python3 -c 'import json, sys, jsonschema; "
      "jsonschema.validate(json.load(open(sys.argv[1])), json.load(open(sys.argv[2])))' '" +
      path + "' '" + schema + "' 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[512];
  while (size_t n = fread(buf, 1, sizeof buf, p)) out.append(buf, n);
  const int rc = ::pclose(p);
  EXPECT_TRUE(WIFEXITED(rc) && WEXITSTATUS(rc) == 0) << out;

  GDALAllRegister();
  const char* drivers[] = {"GeoJSON", nullptr};
  GDALDatasetH ds = GDALOpenEx(path.c_str(), GDAL_OF_VECTOR | GDAL_OF_READONLY, drivers, nullptr, nullptr);
  ASSERT_NE(ds, nullptr) << "GDAL cannot open the export";
  ASSERT_EQ(GDALDatasetGetLayerCount(ds), 1);
  OGRLayerH layer = GDALDatasetGetLayer(ds, 0);
  EXPECT_EQ(OGR_L_GetFeatureCount(layer, 1), 2);
  OGRSpatialReferenceH srs = OGR_L_GetSpatialRef(layer);
  ASSERT_NE(srs, nullptr);
  EXPECT_TRUE(OSRIsGeographic(srs));
  OGRSpatialReferenceH wgs84 = OSRNewSpatialReference(nullptr);
  OSRSetWellKnownGeogCS(wgs84, "WGS84");
  EXPECT_TRUE(OSRIsSameGeogCS(srs, wgs84));
  OSRDestroySpatialReference(wgs84);
  OGRFeatureDefnH defn = OGR_L_GetLayerDefn(layer);
  const int id_field = OGR_FD_GetFieldIndex(defn, "region_id");
  const int conf_field = OGR_FD_GetFieldIndex(defn, "confidence");
  ASSERT_GE(id_field, 0);
  ASSERT_GE(conf_field, 0);
  std::set<std::string> ids;
  OGR_L_ResetReading(layer);
  while (OGRFeatureH f = OGR_L_GetNextFeature(layer)) {
    ids.insert(OGR_F_GetFieldAsString(f, id_field));
    OGRGeometryH g = OGR_F_GetGeometryRef(f);
    EXPECT_EQ(wkbFlatten(OGR_G_GetGeometryType(g)), wkbPolygon);
    EXPECT_TRUE(OGR_G_IsValid(g));
    OGREnvelope env;
    OGR_G_GetEnvelope(g, &env);
    EXPECT_NEAR(env.MinX, 139.7671, 0.01);  // lon
    EXPECT_NEAR(env.MinY, 35.6812, 0.01);   // lat
    EXPECT_GT(env.MaxX, env.MinX);
    EXPECT_GT(OGR_G_Area(g), 0.0);
    OGR_F_Destroy(f);
  }
  GDALClose(ds);
  EXPECT_EQ(ids, (std::set<std::string>{"r-added", "r-removed"}));
}

TEST(WebServerStart, ABadOrTakenHttpListenFailsStartUpNamingTheKey) {
  t::TempDir dir;
  auto config = t::TestConfig(dir.path());
  config.http.listen = "no-port-here";
  auto bad = hdmap::server::MapServer::Start(config);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), hdmap::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("http.listen"), std::string::npos) << bad.status().ToString();
  config.http.listen = "127.0.0.1:0";
  auto first = hdmap::server::MapServer::Start(config);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  t::TempDir dir2;
  auto config2 = t::TestConfig(dir2.path());
  config2.http.listen = "127.0.0.1:" + std::to_string((*first)->http_port());
  auto taken = hdmap::server::MapServer::Start(config2);
  ASSERT_FALSE(taken.ok());
  EXPECT_EQ(taken.status().code(), hdmap::StatusCode::kUnavailable);
  EXPECT_NE(taken.status().message().find("http.listen"), std::string::npos) << taken.status().ToString();
  // The gRPC port the same: a taken port is an error, not a shared one.
  config2.http.listen = "";
  config2.listen_address = "127.0.0.1:" + std::to_string((*first)->port());
  auto grpc_taken = hdmap::server::MapServer::Start(config2);
  ASSERT_FALSE(grpc_taken.ok());
  EXPECT_EQ(grpc_taken.status().code(), hdmap::StatusCode::kUnavailable);
  (*first)->Shutdown();
}

TEST(TileRaster, ShadesTheCellsAndIsDeterministic) {
  const hdmap::core::Tile tile = t::MakeTile({1, 0}, 7);
  auto a = hdmap::server::RenderTileRasterPng(tile);
  auto b = hdmap::server::RenderTileRasterPng(tile);
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(*a, *b);
  const hdmap::core::Tile empty({1, 0}, t::MapTileConfig());
  auto e = hdmap::server::RenderTileRasterPng(empty);
  ASSERT_TRUE(e.ok());
  EXPECT_LT(e->size(), a->size()) << "an empty tile is a transparent square";
  hdmap::server::RasterOptions bad;
  bad.size_px = 4;
  EXPECT_EQ(hdmap::server::RenderTileRasterPng(tile, bad).status().code(), hdmap::StatusCode::kInvalidArgument);
}

}  // namespace
