// Optional TLS with a self-signed certificate generated here with the openssl CLI: a client that
// trusts it talks (with its token); a plaintext client and a client trusting another CA cannot.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "service_fixtures.hpp"
#include "testing/cli_run.hpp"

// Last: it pulls in <resolv.h>, whose _res macro breaks Eigen headers included after it.
#include <httplib.h>

namespace {

using hdmap::StatusCode;
namespace t = hdmap::testing;

bool MakeSelfSigned(const std::string& dir, const std::string& name) {
  const std::string cmd =
      "openssl req -x509 -newkey rsa:2048 -nodes -days 1 -subj /CN=localhost"
      " -addext subjectAltName=DNS:localhost,IP:127.0.0.1 -keyout " +
      dir + "/" + name + ".key -out " + dir + "/" + name + ".pem > " + dir + "/openssl.log 2>&1";
  return std::system(cmd.c_str()) == 0;
}

TEST(Tls, SelfSignedCertificate) {
  t::TempDir dir;
  ASSERT_TRUE(MakeSelfSigned(dir.path(), "server")) << "openssl CLI failed";
  ASSERT_TRUE(MakeSelfSigned(dir.path(), "other"));
  auto config = t::TestConfig(dir.path());
  config.tls.cert_file = dir.path() + "/server.pem";
  config.tls.key_file = dir.path() + "/server.key";
  auto server = hdmap::server::MapServer::Start(config);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  const std::string addr = "127.0.0.1:" + std::to_string((*server)->port());

  hdmap::client::ClientConfig cc;
  cc.tls = true;
  cc.ca_cert_pem = t::ReadFileBytes(dir.path() + "/server.pem");
  cc.token = t::kAdminToken;
  cc.deadline_ms = 5000;
  auto secure = hdmap::client::MapClient::Connect(addr, cc);
  auto info = secure->GetServerInfo();
  ASSERT_TRUE(info.ok()) << info.status().ToString();
  EXPECT_NE(std::find(info->features.begin(), info->features.end(), "tls"), info->features.end());
  ASSERT_TRUE(secure->CreateMap(t::MapRequest("secure-map")).ok());
  EXPECT_TRUE(secure->GetMapInfo("secure-map").ok());

  hdmap::client::ClientConfig plain;
  plain.token = t::kAdminToken;
  plain.deadline_ms = 1500;
  EXPECT_EQ(hdmap::client::MapClient::Connect(addr, plain)->GetServerInfo().status().code(), StatusCode::kUnavailable);

  hdmap::client::ClientConfig wrong = cc;
  wrong.ca_cert_pem = t::ReadFileBytes(dir.path() + "/other.pem");
  wrong.deadline_ms = 1500;
  EXPECT_EQ(hdmap::client::MapClient::Connect(addr, wrong)->GetServerInfo().status().code(), StatusCode::kUnavailable);

  // hdmapctl server info speaks TLS with --ca-cert like every other command; without it, not.
  auto cli =
      t::Hdmapctl("--server " + addr + " --ca-cert " + dir.path() + "/server.pem --json server info", dir.path());
  EXPECT_EQ(cli.exit_code, 0) << cli.err;
  EXPECT_NE(cli.out.find("\"tls\""), std::string::npos) << cli.out;
  auto cli_plain = t::Hdmapctl("--server " + addr + " server info", dir.path());
  EXPECT_NE(cli_plain.exit_code, 0) << cli_plain.out;
  (*server)->Shutdown();
}

// The review page's port speaks HTTPS with the same certificate, and its session cookie is
// Secure there.
TEST(Tls, TheReviewPageIsHttpsWithTheServersCertificateAndASecureCookie) {
  t::TempDir dir;
  ASSERT_TRUE(MakeSelfSigned(dir.path(), "server")) << "openssl CLI failed";
  auto config = t::TestConfig(dir.path());
  config.tls.cert_file = dir.path() + "/server.pem";
  config.tls.key_file = dir.path() + "/server.key";
  config.http.listen = "127.0.0.1:0";
  auto server = hdmap::server::MapServer::Start(config);
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  const int port = (*server)->http_port();
  httplib::SSLClient https("127.0.0.1", port);
  https.set_ca_cert_path((dir.path() + "/server.pem").c_str());
  https.enable_server_certificate_verification(true);
  auto page = https.Get("/");
  ASSERT_TRUE(page) << "HTTPS error " << static_cast<int>(page.error());
  EXPECT_EQ(page->status, 200);
  auto login = https.Post("/api/login", "{\"token\": \"" + t::kEngineerToken + "\"}", "application/json");
  ASSERT_TRUE(login);
  EXPECT_EQ(login->status, 200) << login->body;
  EXPECT_NE(login->get_header_value("Set-Cookie").find("; Secure"), std::string::npos);
  httplib::Client plain("127.0.0.1", port);
  plain.set_read_timeout(2, 0);
  auto refused = plain.Get("/");
  EXPECT_TRUE(!refused || refused->status != 200) << "no plain HTTP on the HTTPS port";
  (*server)->Shutdown();
}

TEST(Tls, MissingCertificateFailsStartUp) {
  t::TempDir dir;
  auto config = t::TestConfig(dir.path());
  config.tls.cert_file = dir.path() + "/absent.pem";
  config.tls.key_file = dir.path() + "/absent.key";
  auto server = hdmap::server::MapServer::Start(config);
  ASSERT_FALSE(server.ok());
  EXPECT_NE(server.status().message().find("tls.cert_file"), std::string::npos) << server.status().ToString();
}

}  // namespace
