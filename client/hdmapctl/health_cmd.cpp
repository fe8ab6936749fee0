// hdmapctl health: the grpc.health.v1 check of hdmapd (the container health check). Exit 0 when
// SERVING, 1 otherwise (NOT_SERVING during shutdown), 4 when unreachable.
#include <iostream>

#include "service_common.hpp"

namespace hdmap::cli {

void AddHealthCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto service = std::make_shared<std::string>();
  auto* h = app.add_subcommand("health", "grpc.health.v1 check of the server (exit 0 when SERVING)");
  h->add_option("--service", *service, "service name (default: the server as a whole)");
  h->callback([service, &g, exit_code] {
    auto client = ConnectService(g);
    if (!client.ok()) {
      *exit_code = Fail(client.status());
      return;
    }
    auto s = (*client)->CheckHealth(*service);
    if (!s.ok()) {
      *exit_code = Fail(s.status());
      return;
    }
    if (g.json) {
      PrintJson({{"status", *s}});
    } else {
      std::cout << *s << "\n";
    }
    *exit_code = *s == "SERVING" ? kExitOk : kExitNegative;
  });
}

}  // namespace hdmap::cli
