// hdmapctl jobs list|show|watch|cancel|revert: the jobs of a map (drive logs, review applies, reverts).
#include <functional>
#include <iomanip>
#include <iostream>

#include "service_common.hpp"

namespace hdmap::cli {
namespace {

std::string StateName(hdmap::v1::JobState s) {
  std::string n = hdmap::v1::JobState_Name(s);
  if (n.rfind("JOB_", 0) == 0) n = n.substr(4);
  for (char& c : n) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return n;
}

void PrintJobLine(const hdmap::v1::Job& j) {
  std::cout << std::left << std::setw(24) << j.job_id() << " " << std::setw(10) << StateName(j.state()) << " map "
            << j.map_id();
  switch (j.kind()) {
    case hdmap::v1::JOB_KIND_REVIEW_APPLY:
      std::cout << " apply region " << j.target_id();
      break;
    case hdmap::v1::JOB_KIND_REVERT:
      std::cout << " revert job " << j.target_id();
      break;
    default:
      std::cout << " log " << j.log_id() << " vehicle " << j.vehicle_id();
  }
  if (!j.progress().stage().empty()) {
    std::cout << " [" << j.progress().stage() << " " << j.progress().frames_done() << "/" << j.progress().frames_total()
              << "]";
  }
  if (!j.error().empty()) std::cout << " error: " << j.error();
  std::cout << "\n";
}

struct ListFlags {
  std::string map, vehicle, state;
  uint32_t limit = 100;
  bool results = false;
};

int RunList(const ListFlags& f, const GlobalOptions& g) {
  hdmap::v1::ListJobsRequest req;
  req.set_map_id(f.map);
  req.set_vehicle_id(f.vehicle);
  auto st = ParseEnumFlag(f.state, "--state", hdmap::v1::JobState_descriptor(), "JOB_");
  if (!st.ok()) return Fail(st.status());
  req.set_state(static_cast<hdmap::v1::JobState>(*st));
  req.set_limit(f.limit);
  req.set_include_results(f.results);
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto jobs = (*client)->ListJobs(req);
  if (!jobs.ok()) return Fail(jobs.status());
  if (g.json) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& j : *jobs) a.push_back(ProtoToJson(j));
    PrintJson({{"jobs", a}});
  } else {
    if (jobs->empty()) std::cout << "no jobs\n";
    for (const auto& j : *jobs) PrintJobLine(j);
  }
  return kExitOk;
}

int RunShow(const std::string& id, const GlobalOptions& g) {
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto j = (*client)->GetJob(id);
  if (!j.ok()) return Fail(j.status());
  if (g.json) {
    PrintJson({{"job", ProtoToJson(*j)}});
  } else {
    PrintJobLine(*j);
    if (j->has_result()) {
      const auto& r = j->result();
      std::cout << "frames " << r.frames_total() << " accepted " << r.frames_accepted() << " rejected "
                << r.frames_rejected() << " tiles updated " << r.tiles_updated() << " report "
                << (r.report_id().empty() ? "-" : r.report_id()) << "\n";
      for (const auto& fq : r.frames()) {
        if (!fq.accepted()) std::cout << "  frame " << fq.index() << " rejected: " << fq.reject_reason() << "\n";
      }
    }
  }
  return kExitOk;
}

int RunWatch(const std::string& id, const GlobalOptions& g) {
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  hdmap::v1::Job last;
  Status s = (*client)->WatchJob(id, [&](const hdmap::v1::Job& j) {
    last = j;
    if (!g.json) {
      std::cout << StateName(j.state());
      if (!j.progress().stage().empty()) {
        std::cout << " " << j.progress().stage() << " " << j.progress().frames_done() << "/"
                  << j.progress().frames_total() << " frames, ETA " << j.progress().eta_s() << " s";
      }
      std::cout << std::endl;
    }
    return true;
  });
  if (!s.ok()) return Fail(s);
  if (g.json) PrintJson({{"job", ProtoToJson(last)}});
  if (!g.json && !last.error().empty()) std::cout << "error: " << last.error() << "\n";
  return last.state() == hdmap::v1::JOB_SUCCEEDED ? kExitOk : kExitNegative;
}

// Calls `rpc` on a connected client and prints the job it returns.
int RunJobCall(const GlobalOptions& g, const std::function<Result<v1::Job>(client::MapClient&)>& rpc) {
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto j = rpc(**client);
  if (!j.ok()) return Fail(j.status());
  if (g.json) {
    PrintJson({{"job", ProtoToJson(*j)}});
  } else {
    PrintJobLine(*j);
  }
  return kExitOk;
}

}  // namespace

void AddJobsCommands(CLI::App& app, GlobalOptions& g, int* exit_code) {
  auto* jobs = app.add_subcommand("jobs", "processing jobs (one per committed drive log)");
  jobs->require_subcommand(1);
  auto lf = std::make_shared<ListFlags>();
  auto* list = jobs->add_subcommand("list", "list jobs, newest first");
  list->add_option("--map", lf->map, "only this map");
  list->add_option("--vehicle", lf->vehicle, "only this vehicle");
  list->add_option("--state", lf->state, "queued|running|succeeded|failed|cancelled");
  list->add_option("--limit", lf->limit, "at most this many, paged through (default 100; 0 = all)");
  list->add_flag("--results", lf->results, "include the job results (--json)");
  list->callback([lf, &g, exit_code] { *exit_code = RunList(*lf, g); });
  auto id = std::make_shared<std::string>();
  auto* show = jobs->add_subcommand("show", "one job with its result");
  show->add_option("id", *id, "job id")->required();
  show->callback([id, &g, exit_code] { *exit_code = RunShow(*id, g); });
  auto* watch = jobs->add_subcommand("watch", "follow a job until it ends (exit 0 succeeded, 1 failed/cancelled)");
  watch->add_option("id", *id, "job id")->required();
  watch->callback([id, &g, exit_code] { *exit_code = RunWatch(*id, g); });
  auto* cancel = jobs->add_subcommand("cancel", "cancel a job");
  cancel->add_option("id", *id, "job id")->required();
  cancel->callback(
      [id, &g, exit_code] { *exit_code = RunJobCall(g, [id](client::MapClient& c) { return c.CancelJob(*id); }); });
  auto map = std::make_shared<std::string>();
  auto* revert = jobs->add_subcommand(
      "revert", "undo what an applied job committed, in a new map version (prints the revert job; watch it)");
  revert->add_option("id", *id, "the applied job's id")->required();
  revert->add_option("--map", *map, "the map it was applied to")->required();
  revert->callback([map, id, &g, exit_code] {
    *exit_code = RunJobCall(g, [map, id](client::MapClient& c) { return c.RevertJob(*map, *id); });
  });
}

}  // namespace hdmap::cli
