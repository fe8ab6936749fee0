// The real hdmapd binary (a child process on 127.0.0.1) driven by the real hdmapctl binary and
// the client library: config strictness at start-up, flags over the config file, the CLI's
// upload / jobs / tiles / changes commands with --json, and SIGTERM -> exit 0. The test opens the
// same embedded store from its own process to play the worker (a split deployment).
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "hdmap/storage/stores.hpp"
#include "service_fixtures.hpp"
#include "testing/cli_run.hpp"
#include "testing/pg_database.hpp"
#include "testing/s3_server.hpp"
#include "testing/server_process.hpp"

namespace {

namespace t = hdmap::testing;
namespace v1 = hdmap::v1;

const std::string kHdmapd = std::string(HDMAP_BINARY_DIR) + "/server/hdmapd";
const std::string kHdmapctl = std::string(HDMAP_BINARY_DIR) + "/client/hdmapctl";

struct CliRun {
  int exit_code = -1;
  std::string out, err;
  nlohmann::json Json() const {
    try {
      return nlohmann::json::parse(out);
    } catch (const std::exception& e) {
      ADD_FAILURE() << "stdout is not one JSON object: " << out << "\nstderr: " << err;
      return {};
    }
  }
};

CliRun Cli(const std::string& env_and_args, const std::string& dir) {
  const std::string err_path = dir + "/cli_stderr.txt";
  const std::string cmd = env_and_args.substr(0, env_and_args.find("@@")) + " " + kHdmapctl + " " +
                          env_and_args.substr(env_and_args.find("@@") + 2) + " 2>" + err_path;
  const auto run = hdmap::testing::RunCommand(cmd, err_path);
  CliRun r;
  r.exit_code = run.exit_code;
  r.out = run.out;
  r.err = run.err;
  return r;
}

std::string WriteConfig(const std::string& dir, const std::string& extra = "") {
  t::WriteText(dir + "/tokens.yaml", t::TokensYaml());
  return t::WriteText(dir + "/hdmap.yaml",
                      "server:\n  listen: 127.0.0.1:1\n  worker_threads: 4\n  log_level: info\n"
                      "storage:\n  root: store\n"
                      "auth:\n  tokens_file: tokens.yaml\n"
                      "watch:\n  poll_interval_ms: 20\n"
                      "workers:\n  threads: 0\n" +  // these tests play the worker themselves
                          extra);
}

TEST(HdmapdProcess, StrictConfigFailsStartUpNamingTheKey) {
  t::TempDir dir;
  const std::string bad = WriteConfig(dir.path(), "limits:\n  max_points_per_frame: 0\n");
  t::ServerProcess p1(kHdmapd, {"--config", bad}, dir.path() + "/err1.txt");
  EXPECT_EQ(p1.port(), 0);
  EXPECT_EQ(p1.exit_code(), 2);
  EXPECT_NE(p1.Stderr().find("limits.max_points_per_frame"), std::string::npos) << p1.Stderr();
  const std::string unknown = WriteConfig(dir.path(), "uploads:\n  expire_after: 10\n");
  t::ServerProcess p2(kHdmapd, {"--config", unknown}, dir.path() + "/err2.txt");
  EXPECT_EQ(p2.exit_code(), 2);
  EXPECT_NE(p2.Stderr().find("uploads.expire_after"), std::string::npos) << p2.Stderr();
  // A flag is validated like the file.
  const std::string good = WriteConfig(dir.path());
  t::ServerProcess p3(kHdmapd, {"--config", good, "--log-level", "chatty"}, dir.path() + "/err3.txt");
  EXPECT_EQ(p3.exit_code(), 2);
  EXPECT_NE(p3.Stderr().find("server.log_level"), std::string::npos) << p3.Stderr();
  // The shipped example parses (it then fails only on its absent tokens file).
  t::ServerProcess p4(kHdmapd,
                      {"--config", std::string(HDMAP_SOURCE_DIR) + "/deploy/hdmap.example.yaml", "--listen",
                       "127.0.0.1:0", "--data-dir", dir.path() + "/ex"},
                      dir.path() + "/err4.txt");
  EXPECT_EQ(p4.exit_code(), 2);
  EXPECT_NE(p4.Stderr().find("/etc/hdmap/tokens.yaml"), std::string::npos) << p4.Stderr();
}

// A server that accepts the connection and never answers: --timeout bounds the call, and the
// CLI reports DEADLINE_EXCEEDED as such (the client library used to call it UNAVAILABLE) with
// the "unreachable or refused" exit code.
TEST(HdmapdProcess, CliTimeoutEndsACallToASilentServerWithDeadlineExceeded) {
  t::TempDir dir;
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  ASSERT_GE(fd, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = 0;
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  ASSERT_EQ(::listen(fd, 8), 0);  // the kernel completes the handshake; nobody reads
  socklen_t len = sizeof a;
  ASSERT_EQ(::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len), 0);
  const std::string addr = "127.0.0.1:" + std::to_string(ntohs(a.sin_port));
  const auto t0 = std::chrono::steady_clock::now();
  auto r = Cli("HDMAP_SERVER=" + addr + " @@jobs list --timeout 0.5", dir.path());
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ::close(fd);
  EXPECT_EQ(r.exit_code, 4) << r.err;
  EXPECT_NE(r.err.find("DEADLINE_EXCEEDED"), std::string::npos) << r.err;
  EXPECT_LT(s, 8.0) << "the 0.5 s deadline bounded the call, not the 10 s default";
  auto bad = Cli("HDMAP_SERVER=" + addr + " @@jobs list --timeout 0", dir.path());
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
}

TEST(HdmapdProcess, CliAgainstTheRealServer) {
  t::TempDir dir;
  const std::string cfg = WriteConfig(dir.path());
  t::ServerProcess server(kHdmapd, {"--config", cfg, "--listen", "127.0.0.1:0"}, dir.path() + "/hdmapd.log");
  ASSERT_GT(server.port(), 0) << server.Stderr();
  const std::string addr = server.address();
  // grpc.health.v1, as the container health check runs it, and through hdmapctl.
  auto health = Cli("HDMAP_SERVER=" + addr + " @@health", dir.path());
  EXPECT_EQ(health.exit_code, 0) << health.err;
  EXPECT_EQ(health.out, "SERVING\n");
  {
    const std::string cmd = kHdmapd + " --health-check " + addr + " > " + dir.path() + "/probe.txt";
    EXPECT_EQ(std::system(cmd.c_str()), 0);
    EXPECT_EQ(t::ReadFileBytes(dir.path() + "/probe.txt"), "SERVING\n");
  }

  // Map + base map through the client library.
  auto admin = t::ClientAs(server.port(), t::kAdminToken);
  ASSERT_TRUE(admin->CreateMap(t::MapRequest("city")).ok());
  std::vector<std::string> blobs;
  for (auto k : {hdmap::core::TileKey{0, 0}, {1, 0}, {0, 1}}) blobs.push_back(t::ExactBlob(t::MakeTile(k, 7), "city"));
  ASSERT_TRUE(admin->ImportBaseMap("city", "base", false, blobs).ok());

  const std::string log = dir.path() + "/drive.hdlog";
  const uint64_t size = t::WriteDriveLog(log, t::LogHeader("drive-cli", "veh-7", "city"), 20, 1500);
  const std::string veh = "HDMAP_SERVER=" + addr + " HDMAP_TOKEN=" + t::kVehicleToken + " @@";
  auto up = Cli(veh + "--json upload " + log + " --chunk-mb 0.25 --window-mb 1", dir.path());
  ASSERT_EQ(up.exit_code, 0) << up.err;
  const auto uj = up.Json();
  const std::string job_id = uj.value("job_id", "");
  ASSERT_FALSE(job_id.empty());
  EXPECT_EQ(uj["bytes"].get<uint64_t>(), size);
  EXPECT_NE(up.err.find("MB/s"), std::string::npos) << "progress on stderr: " << up.err;
  EXPECT_NE(up.err.find("ETA"), std::string::npos);
  auto again = Cli(veh + "--json upload " + log, dir.path());
  ASSERT_EQ(again.exit_code, 0) << again.err;
  EXPECT_TRUE(again.Json()["duplicate"].get<bool>());

  auto jobs = Cli(veh + "--json jobs list", dir.path());
  ASSERT_EQ(jobs.exit_code, 0) << jobs.err;
  // The server's maps.
  const std::string as_reader = "HDMAP_SERVER=" + addr + " HDMAP_TOKEN=" + t::kReaderToken + " @@";
  auto maps = Cli(as_reader + "map list --json", dir.path());
  ASSERT_EQ(maps.exit_code, 0) << maps.err;
  ASSERT_EQ(maps.Json()["maps"].size(), 1u);
  EXPECT_EQ(maps.Json()["maps"][0]["map_id"], "city");
  auto one = Cli(as_reader + "map get city", dir.path());
  ASSERT_EQ(one.exit_code, 0) << one.err;
  EXPECT_EQ(one.out.rfind("city", 0), 0u) << one.out;
  auto none = Cli(as_reader + "map get nope", dir.path());
  EXPECT_NE(none.exit_code, 0);
  EXPECT_NE(none.err.find("NOT_FOUND"), std::string::npos) << none.err;
  // Global flags anywhere on the line, kubectl-style: the same answer.
  auto jobs_flag_last = Cli(veh + "jobs list --json --timeout 5", dir.path());
  ASSERT_EQ(jobs_flag_last.exit_code, 0) << jobs_flag_last.err;
  EXPECT_EQ(jobs_flag_last.out, jobs.out);
  const auto jj = jobs.Json();
  ASSERT_EQ(jj["jobs"].size(), 1u);
  EXPECT_EQ(jj["jobs"][0]["state"], "JOB_QUEUED");
  EXPECT_EQ(jj["jobs"][0]["job_id"], job_id);
  EXPECT_TRUE(jj["jobs"][0]["created_ns"].is_number()) << "64-bit integers are JSON numbers";

  // The worker, in this process, over the same store: finishes the job and publishes a report.
  hdmap::storage::EmbeddedStoreConfig sc;
  sc.root = dir.path() + "/store";
  auto stores = hdmap::storage::OpenEmbeddedStore(sc);
  ASSERT_TRUE(stores.ok()) << stores.status().ToString();
  auto leased = stores->jobs->Lease("test-worker", 60000);
  ASSERT_TRUE(leased.ok() && leased->has_value()) << leased.status().ToString();
  hdmap::storage::JobCommit commit;
  commit.map_id = "city";
  commit.job_id = job_id;
  commit.tiles.push_back(t::TileWriteOf(t::MakeTile({1, 0}, 8), "city"));
  hdmap::storage::ChangeReport rep;
  rep.map_id = "city";
  rep.job_id = job_id;
  hdmap::storage::ChangeRegion a;
  a.region_id = "kiosk";
  a.map_id = "city";
  a.type = hdmap::storage::ChangeType::kAdded;
  a.bbox_min = {36, 4, 0};
  a.bbox_max = {44, 12, 3};
  a.confidence = 0.9;
  a.tiles = {{1, 0}};
  a.state = hdmap::storage::RegionState::kConfirmed;
  hdmap::storage::ChangeRegion r = a;
  r.region_id = "wall";
  r.type = hdmap::storage::ChangeType::kRemoved;
  r.bbox_min = {8, 8, 0};
  r.bbox_max = {12, 20, 3};
  rep.regions = {a, r};
  commit.report = rep;
  ASSERT_TRUE(stores->tiles->CommitJob(commit).ok());
  v1::JobResult result;
  result.set_frames_total(20);
  result.set_frames_accepted(20);
  ASSERT_TRUE(
      stores->jobs->Finish(job_id, "test-worker", hdmap::storage::JobState::kSucceeded, result.SerializeAsString(), "")
          .ok());
  auto watch = Cli(veh + "--json jobs watch " + job_id, dir.path());
  EXPECT_EQ(watch.exit_code, 0) << watch.err;
  EXPECT_EQ(watch.Json()["job"]["state"], "JOB_SUCCEEDED");
  EXPECT_EQ(watch.Json()["job"]["result"]["frames_total"], 20);

  // Tiles through a client config file (server + token) instead of env vars.
  const std::string client_cfg =
      t::WriteText(dir.path() + "/hdmapctl.yaml", "server: " + addr + "\ntoken: " + t::kReaderToken + "\n");
  const std::string reader = "HDMAP_CONFIG=" + client_cfg + " @@";
  auto list = Cli(reader + "--json tiles list --map city --bbox 0,0,63,31", dir.path());
  ASSERT_EQ(list.exit_code, 0) << list.err;
  EXPECT_EQ(list.Json()["tiles"].size(), 2u);
  const std::string cache = dir.path() + "/tile-cache";
  auto f1 = Cli(reader + "--json tiles fetch --map city --cache " + cache, dir.path());
  ASSERT_EQ(f1.exit_code, 0) << f1.err;
  EXPECT_EQ(f1.Json()["fetched"], 3);
  EXPECT_EQ(f1.Json()["map_version"], 2);
  auto f2 = Cli(reader + "--json tiles fetch --map city --cache " + cache, dir.path());
  ASSERT_EQ(f2.exit_code, 0) << f2.err;
  EXPECT_EQ(f2.Json()["fetched"], 0) << "nothing newer";
  EXPECT_EQ(f2.Json()["bytes"], 0);
  // The reader may look at change regions, not at the jobs.
  auto looked = Cli(reader + "changes list --map city", dir.path());
  EXPECT_EQ(looked.exit_code, 0) << looked.err;
  // map set writes exactly the settings given (an update_mask); a reader may not.
  auto refused = Cli(reader + "map set city --confirmations 2", dir.path());
  EXPECT_EQ(refused.exit_code, 4) << refused.err;
  auto bad_policy = Cli(reader + "map set city --review-policy sometimes", dir.path());
  EXPECT_EQ(bad_policy.exit_code, 2) << bad_policy.err;
  const std::string as_admin = "HDMAP_SERVER=" + addr + " HDMAP_TOKEN=" + t::kAdminToken + " @@";
  auto set = Cli(as_admin + "--json map set city --confirmations 2", dir.path());
  ASSERT_EQ(set.exit_code, 0) << set.err;
  EXPECT_EQ(set.Json()["map"]["settings"]["confirmations_k"], 2);
  EXPECT_EQ(set.Json()["map"]["settings"]["review_policy"], "REVIEW_POLICY_REVIEW") << "not in the mask: kept";
  // The server's error detail is shown: why, which field, which resource.
  auto nowhere = Cli(reader + "map get atlantis", dir.path());
  EXPECT_EQ(nowhere.exit_code, 3) << nowhere.err;
  EXPECT_NE(nowhere.err.find("[reason MAP_NOT_FOUND; field map_id; map 'atlantis']"), std::string::npos) << nowhere.err;
  auto denied = Cli(reader + "jobs list --map city", dir.path());
  EXPECT_EQ(denied.exit_code, 4);
  EXPECT_NE(denied.err.find("PERMISSION_DENIED"), std::string::npos) << denied.err;

  // Changes as the engineer (flags override the config file's token).
  const std::string eng = "HDMAP_CONFIG=" + client_cfg + " @@--token " + t::kEngineerToken + " ";
  auto cl = Cli(eng + "--json changes list --map city --type added", dir.path());
  ASSERT_EQ(cl.exit_code, 0) << cl.err;
  ASSERT_EQ(cl.Json()["regions"].size(), 1u);
  EXPECT_EQ(cl.Json()["regions"][0]["region_id"], "kiosk");
  auto show = Cli(eng + "--json changes show --map city wall", dir.path());
  ASSERT_EQ(show.exit_code, 0) << show.err;
  EXPECT_EQ(show.Json()["region"]["type"], "CHANGE_REMOVED");
  auto acc = Cli(eng + "--json changes accept --map city kiosk --comment 'seen on site'", dir.path());
  ASSERT_EQ(acc.exit_code, 0) << acc.err;
  EXPECT_EQ(acc.Json()["region"]["review"], "REVIEW_ACCEPTED");
  EXPECT_TRUE(acc.Json()["apply_pending"].get<bool>());
  auto rej = Cli(eng + "changes reject --map city wall", dir.path());
  EXPECT_EQ(rej.exit_code, 0) << rej.err;
  auto again_acc = Cli(eng + "changes accept --map city kiosk", dir.path());
  EXPECT_EQ(again_acc.exit_code, 4) << "already reviewed";

  const std::string geojson = dir.path() + "/changes.geojson";
  auto ex = Cli(eng + "--json changes export --map city --geojson " + geojson, dir.path());
  ASSERT_EQ(ex.exit_code, 0) << ex.err;
  std::ifstream gin(geojson);
  const auto gj = nlohmann::json::parse(gin);
  ASSERT_EQ(gj["features"].size(), 2u);
  for (const auto& feat : gj["features"]) {
    const auto& ring = feat["geometry"]["coordinates"][0];
    ASSERT_EQ(ring.size(), 5u);
    EXPECT_EQ(ring[0], ring[4]) << "closed ring";
    // WGS84 near the map origin (Tokyo): lon first.
    EXPECT_NEAR(ring[0][0].get<double>(), 139.7671, 0.01);
    EXPECT_NEAR(ring[0][1].get<double>(), 35.6812, 0.01);
  }
  const std::string png = dir.path() + "/report.png";
  const std::string report_id = stores->reports->ListReports("city", 1)->at(0).report_id;
  auto rd = Cli(eng + "--json changes render " + report_id + " --map city --png " + png, dir.path());
  ASSERT_EQ(rd.exit_code, 0) << rd.err;
  EXPECT_GT(rd.Json()["cells"].get<int>(), 10);
  const std::string bytes = t::ReadFileBytes(png);
  ASSERT_GT(bytes.size(), 1000u);
  EXPECT_EQ(bytes.substr(1, 3), "PNG");
  // Kept beside the test binary for a human look (a build artifact).
  std::filesystem::copy_file(png, std::string(HDMAP_BINARY_DIR) + "/tests/server/last_render.png",
                             std::filesystem::copy_options::overwrite_existing);

  // Usage errors and the server's validation through the CLI.
  auto bad_box = Cli(eng + "tiles list --map city --bbox 1,2,3", dir.path());
  EXPECT_EQ(bad_box.exit_code, 2) << bad_box.err;
  auto bad_lat = Cli(eng + "tiles list --map city --latlon 95,139,96,140", dir.path());
  EXPECT_EQ(bad_lat.exit_code, 2) << bad_lat.err;
  EXPECT_NE(bad_lat.err.find("region.lat_lon_box.min_lat_deg"), std::string::npos) << bad_lat.err;

  // Reverting a job: the applied one gets a queued revert job; one never applied is refused.
  auto rv = Cli(eng + "--json jobs revert " + job_id + " --map city", dir.path());
  ASSERT_EQ(rv.exit_code, 0) << rv.err;
  EXPECT_EQ(rv.Json()["job"]["kind"], "JOB_KIND_REVERT");
  EXPECT_EQ(rv.Json()["job"]["target_id"], job_id);
  EXPECT_EQ(rv.Json()["job"]["state"], "JOB_QUEUED");
  auto rv_bad = Cli(eng + "jobs revert never-applied --map city", dir.path());
  EXPECT_NE(rv_bad.exit_code, 0);
  EXPECT_NE(rv_bad.err.find("never applied"), std::string::npos) << rv_bad.err;

  // SIGTERM: graceful, exit 0.
  EXPECT_EQ(server.Terminate(), 0) << server.Stderr();
  const std::string log_text = server.Stderr();
  EXPECT_NE(log_text.find("event=shutdown_done"), std::string::npos);
  EXPECT_NE(log_text.find("rpc=UploadDriveLog"), std::string::npos) << "structured access log";
  EXPECT_NE(log_text.find("request_id="), std::string::npos);
}

}  // namespace

namespace {

// hdmapd migrate-store: an embedded store (a map and a commit) copied into PostgreSQL + S3 (the
// real servers of the ctest fixture "services") by the real binary; the copy serves the tile; a
// second run is refused (the destination is not empty) and a directory without a store is a usage
// error.
TEST(HdmapdProcess, MigrateStoreCopiesAnEmbeddedStoreIntoPostgresAndS3) {
  t::TempDir src, dst;
  hdmap::testing::PgDatabase db;
  const hdmap::core::TileKey key{1, 2};
  const hdmap::core::Tile tile = t::MakeTile(key, 7);
  {
    hdmap::storage::EmbeddedStoreConfig c;
    c.root = src.path();
    auto s = hdmap::storage::OpenEmbeddedStore(c);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    hdmap::storage::MapInfo m;
    m.map_id = "city";
    m.projector_yaml =
        "projector_type: LocalCartesian\nvertical_datum: WGS84\nmap_origin:\n  latitude: 35.0\n"
        "  longitude: 139.0\n  altitude: 0.0\n";
    m.tile_config = t::MapTileConfig();
    ASSERT_TRUE(s->tiles->CreateMap(m).ok());
    hdmap::storage::JobCommit commit;
    commit.map_id = "city";
    commit.job_id = "base";
    commit.tiles = {t::TileWriteOf(tile, "city")};
    ASSERT_TRUE(s->tiles->CommitJob(commit).ok());
  }
  t::WriteText(dst.path() + "/secret", t::S3ServerFile("secret_key") + "\n");
  const std::string yaml =
      t::WriteText(dst.path() + "/hdmap.yaml",
                   "storage:\n  backend: postgres\n  root: " + dst.path() + "/store\n  database_url: \"" + db.url() +
                       "\"\n  s3:\n    endpoint: \"" + t::S3ServerFile("endpoint") + "\"\n    bucket: hdmap-migrate-" +
                       std::to_string(::getpid()) + "\n    create_bucket: true\n    access_key: \"" +
                       t::S3ServerFile("access_key") + "\"\n    secret_key_file: secret\n");
  const std::string err = dst.path() + "/err.txt";
  auto run = [&](const std::string& from) {
    return t::RunCommand(kHdmapd + " migrate-store --from " + from + " --config " + yaml + " 2>" + err, err);
  };
  auto first = run(src.path());
  ASSERT_EQ(first.exit_code, 0) << first.out << first.err;
  EXPECT_NE(first.out.find("copied 1 maps, 1 tile versions, 2 blobs"), std::string::npos) << first.out;

  auto loaded = hdmap::server::LoadServerConfig(yaml);
  ASSERT_TRUE(loaded.ok());
  auto sc = hdmap::server::MakeStoreConfig(*loaded);
  ASSERT_TRUE(sc.ok()) << sc.status().ToString();
  auto copy = hdmap::storage::OpenEmbeddedStore(*sc);
  ASSERT_TRUE(copy.ok()) << copy.status().ToString();
  auto blob = copy->tiles->ReadTileBlob("city", key, 0, 1);
  ASSERT_TRUE(blob.ok()) << blob.status().ToString();
  EXPECT_EQ(*blob, t::ExactBlob(tile, "city"));

  auto again = run(src.path());
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.err.find("not empty"), std::string::npos) << again.err;
  auto nothing = run(dst.path() + "/no-such-store");
  EXPECT_EQ(nothing.exit_code, 2);
  EXPECT_NE(nothing.err.find("no embedded store"), std::string::npos) << nothing.err;
}

}  // namespace
