// hdmapctl: the command-line client of hdmap. One file per subcommand group; conventions
// (--json, --version, exit codes) in docs/cli.md.
#include <cstdlib>
#include <iostream>

#include "cli_common.hpp"
#include "hdmap/version.hpp"

namespace hdmap::cli {

int Fail(const Status& s) {
  // The server's machine-readable detail, when it sent one: why, which field, which resource.
  std::string detail;
  if (const ErrorDetail* d = s.detail()) {
    auto add = [&](const std::string& part) { detail += (detail.empty() ? " [" : "; ") + part; };
    if (!d->reason.empty()) add("reason " + d->reason);
    if (!d->field.empty()) add("field " + d->field);
    if (!d->resource_type.empty()) add(d->resource_type + " '" + d->resource_name + "'");
    if (d->retry_after_ms > 0) add("retry after " + std::to_string(d->retry_after_ms) + " ms");
    if (!detail.empty()) detail += "]";
  }
  std::fprintf(stderr, "hdmapctl: %s%s\n", s.ToString().c_str(), detail.c_str());
  switch (s.code()) {
    case StatusCode::kInvalidArgument:
    case StatusCode::kOutOfRange:
      return kExitUsage;
    case StatusCode::kNotFound:
    case StatusCode::kDataLoss:
      return kExitInput;
    case StatusCode::kUnavailable:
    case StatusCode::kDeadlineExceeded:
    case StatusCode::kUnauthenticated:
    case StatusCode::kPermissionDenied:
    case StatusCode::kResourceExhausted:
    case StatusCode::kAborted:
    case StatusCode::kCancelled:
    case StatusCode::kAlreadyExists:
    case StatusCode::kFailedPrecondition:
    case StatusCode::kUnimplemented:
      return kExitService;
    default:
      return kExitInternal;
  }
}

int UsageError(const std::string& message) {
  std::fprintf(stderr, "hdmapctl: %s\n", message.c_str());
  return kExitUsage;
}

void PrintJson(const nlohmann::json& j) { std::cout << j.dump() << std::endl; }

}  // namespace hdmap::cli

int main(int argc, char** argv) {
  using namespace hdmap::cli;
  CLI::App app{"hdmapctl: command-line client of the hdmap map service"};
  app.require_subcommand(1);
  app.set_version_flag("--version", std::string("hdmapctl ") + hdmap::kVersion);
  GlobalOptions g;
  if (const char* env = std::getenv("HDMAP_SERVER")) g.server = env;
  if (!LoadConfigAndEnv(argc, argv, &g)) return kExitUsage;
  app.add_flag("--json", g.json, "print one JSON object on stdout instead of text");
  app.add_option("--server", g.server, "hdmapd address host:port (env HDMAP_SERVER)");
  app.add_option("--token", g.token, "API token (env HDMAP_TOKEN; config file key token)");
  app.add_option("--ca-cert", g.ca_cert, "use TLS, trusting this PEM certificate (env HDMAP_CA_CERT)");
  app.add_option("--tls-server-name", g.tls_server_name, "expected name in the server's certificate");
  app.add_option("--config", g.config_file,
                 "client config file (env HDMAP_CONFIG; default ~/.config/hdmap/hdmapctl.yaml)");
  app.add_option("--timeout", g.timeout_s, "deadline of each call to the server, in seconds (streams excepted)")
      ->check(CLI::Range(0.001, 86400.0));
  // Global flags anywhere on the line (`hdmapctl jobs list --json`): subcommands hand the flags
  // they do not know to their parent. Subcommands made after this inherit it.
  app.fallthrough();
  int exit_code = kExitOk;
  AddServerCommands(app, g, &exit_code);
  AddRegisterCommands(app, g, &exit_code);
  AddSimCommands(app, g, &exit_code);
  AddImportCommands(app, g, &exit_code);
  AddMapCommands(app, g, &exit_code);
  AddUploadCommands(app, g, &exit_code);
  AddJobsCommands(app, g, &exit_code);
  AddTilesCommands(app, g, &exit_code);
  AddChangesCommands(app, g, &exit_code);
  AddHealthCommands(app, g, &exit_code);
  AddPipelineCommands(app, g, &exit_code);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return kExitUsage;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hdmapctl: internal error: %s\n", e.what());
    return kExitInternal;
  }
  return exit_code;
}
