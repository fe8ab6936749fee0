// hdmapctl server ...: talk to hdmapd itself.
#include <iostream>

#include "cli_common.hpp"
#include "hdmap/client/map_client.hpp"
#include "service_common.hpp"

namespace hdmap::cli {

void AddServerCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto* server = app.add_subcommand("server", "the hdmapd service itself");
  server->require_subcommand(1);
  auto* info = server->add_subcommand("info", "print the server's version and features");
  info->callback([&g, exit_code] {
    // With the same TLS settings and token as every other command (was always plaintext).
    auto client = ConnectService(g);
    if (!client.ok()) {
      *exit_code = Fail(client.status());
      return;
    }
    auto r = (*client)->GetServerInfo();
    if (!r.ok()) {
      *exit_code = Fail(r.status());
      return;
    }
    if (g.json) {
      PrintJson({{"version", r->version}, {"start_time_ns", r->start_time_ns}, {"features", r->features}});
    } else {
      std::cout << "hdmapd " << r->version << " at " << g.server << "\n";
      std::cout << "features:";
      for (const auto& f : r->features) std::cout << " " << f;
      std::cout << "\n";
    }
  });
}

}  // namespace hdmap::cli
