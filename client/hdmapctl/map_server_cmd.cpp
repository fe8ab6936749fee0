// hdmapctl map list | get | set: the server's maps (ListMaps, GetMapInfo, UpdateMapSettings with an
// update_mask). Usage in docs/cli.md.
#include <iomanip>
#include <iostream>

#include "map_push_cmd.hpp"
#include "service_common.hpp"

namespace hdmap::cli {
namespace {

const char* PolicyName(hdmap::v1::ReviewPolicy p) {
  switch (p) {
    case hdmap::v1::REVIEW_POLICY_AUTO_MERGE:
      return "auto_merge";
    case hdmap::v1::REVIEW_POLICY_REVIEW:
      return "review";
    default:
      return "unspecified";
  }
}

void PrintMap(const hdmap::v1::MapInfo& m) {
  std::cout << std::left << std::setw(24) << m.map_id() << std::right << " v" << std::left << std::setw(8)
            << m.map_version() << std::right << " tiles " << m.tile_layout().tile_size_m() << " m  policy "
            << PolicyName(m.settings().review_policy()) << "  K " << m.settings().confirmations_k() << "\n";
}

// One map as --json {"map": MapInfo} or one line.
int ShowMap(const hdmap::v1::MapInfo& m, const GlobalOptions& g) {
  if (g.json) {
    PrintJson({{"map", ProtoToJson(m)}});
  } else {
    PrintMap(m);
  }
  return kExitOk;
}

int RunList(const GlobalOptions& g) {
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto maps = (*client)->ListMaps();
  if (!maps.ok()) return Fail(maps.status());
  if (g.json) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& m : *maps) a.push_back(ProtoToJson(m));
    PrintJson({{"maps", a}});
    return kExitOk;
  }
  if (maps->empty()) std::cout << "no maps\n";
  for (const auto& m : *maps) PrintMap(m);
  return kExitOk;
}

int RunGet(const std::string& map_id, const GlobalOptions& g) {
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto m = (*client)->GetMapInfo(map_id);
  if (!m.ok()) return Fail(m.status());
  return ShowMap(*m, g);
}

// map set MAP [--review-policy review|auto_merge] [--confirmations K]: writes exactly the given
// settings (UpdateMapSettings with an update_mask).
int RunSet(const std::string& map_id, const std::string& policy, int confirmations, const GlobalOptions& g) {
  hdmap::v1::MapSettings s;
  std::vector<std::string> mask;
  if (!policy.empty()) {
    if (policy == "review") {
      s.set_review_policy(hdmap::v1::REVIEW_POLICY_REVIEW);
    } else if (policy == "auto_merge" || policy == "auto-merge") {
      s.set_review_policy(hdmap::v1::REVIEW_POLICY_AUTO_MERGE);
    } else {
      return UsageError("--review-policy must be review or auto_merge, got '" + policy + "'");
    }
    mask.push_back("review_policy");
  }
  if (confirmations != 0) {
    if (confirmations < 1 || confirmations > 1000) return UsageError("--confirmations must be in [1, 1000]");
    s.set_confirmations_k(static_cast<uint32_t>(confirmations));
    mask.push_back("confirmations_k");
  }
  if (mask.empty()) return UsageError("map set: give --review-policy and/or --confirmations");
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto m = (*client)->UpdateMapSettings(map_id, s, mask);
  if (!m.ok()) return Fail(m.status());
  return ShowMap(*m, g);
}

}  // namespace

void AddMapServerCommands(CLI::App* map, GlobalOptions& g, int* exit_code) {
  auto* list = map->add_subcommand("list", "the server's maps, sorted by id\n  example: hdmapctl map list --json");
  list->callback([&g, exit_code] { *exit_code = RunList(g); });
  auto id = std::make_shared<std::string>();
  auto* get = map->add_subcommand("get", "one of the server's maps\n  example: hdmapctl map get city");
  get->add_option("MAP", *id, "map id")->required();
  get->callback([id, &g, exit_code] { *exit_code = RunGet(*id, g); });
  auto set_id = std::make_shared<std::string>();
  auto policy = std::make_shared<std::string>();
  auto k = std::make_shared<int>(0);
  auto* set = map->add_subcommand("set",
                                  "change a map's review settings (admin)\n  example: hdmapctl map set city "
                                  "--review-policy review --confirmations 2");
  set->add_option("MAP", *set_id, "map id")->required();
  set->add_option("--review-policy", *policy, "review (changes wait for an engineer) or auto_merge");
  set->add_option("--confirmations", *k, "drives that confirm a change region, [1, 1000]");
  set->callback([set_id, policy, k, &g, exit_code] { *exit_code = RunSet(*set_id, *policy, *k, g); });
}

}  // namespace hdmap::cli
