// hdmapctl changes score: a finished job's change report and dynamic-removal figures scored
// against a simulated drive's truth (changes.json), with the matching rule of docs/benchmarks.md
// (tools/sim/evaluate.hpp). What `make demo` prints.
#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <memory>

#include "changes_score_cmd.hpp"
#include "hdmap/tools/sim/evaluate.hpp"
#include "service_common.hpp"

namespace hdmap::cli {
namespace {

struct ScoreFlags {
  std::string job;
  std::string truth;
};

int RunScore(const ScoreFlags& f, const GlobalOptions& g) {
  auto truth = tools::sim::ReadTruthChanges(f.truth);
  if (!truth.ok()) return Fail(truth.status());
  auto client = ConnectService(g);
  if (!client.ok()) return Fail(client.status());
  auto job = (*client)->GetJob(f.job);
  if (!job.ok()) return Fail(job.status());
  if (job->state() != hdmap::v1::JOB_SUCCEEDED) {
    std::cerr << "hdmapctl: job " << f.job << " did not succeed: " << job->error() << "\n";
    return kExitNegative;
  }
  const auto& result = job->result();
  hdmap::v1::GetChangeReportRequest req;
  req.set_report_id(result.report_id());
  auto report = (*client)->GetChangeReport(req);
  if (!report.ok()) return Fail(report.status());
  std::vector<tools::sim::DetectedBox> boxes;
  for (const auto& r : report->report().regions()) {
    boxes.push_back({core::Vec3(r.bbox_min().x(), r.bbox_min().y(), r.bbox_min().z()),
                     core::Vec3(r.bbox_max().x(), r.bbox_max().y(), r.bbox_max().z())});
  }
  const tools::sim::MatchResult m = tools::sim::MatchRegions(*truth, boxes);
  nlohmann::json summary = nlohmann::json::object();
  try {
    summary = nlohmann::json::parse(result.summary_json());
  } catch (const std::exception&) {
  }
  const double sa = summary.value("dynamic_sa", -1.0), da = summary.value("dynamic_da", -1.0);
  nlohmann::json out = {{"job_id", f.job},
                        {"report_id", result.report_id()},
                        {"frames", result.frames_total()},
                        {"registered_frames", result.frames_accepted()},
                        {"change_regions", m.regions},
                        {"matched_regions", m.matched_regions},
                        {"true_changes", m.truths},
                        {"observable_changes", m.observable_truths},
                        {"found_changes", m.matched_observable_truths},
                        {"region_precision", m.precision},
                        {"region_recall", m.recall},
                        {"dynamic_sa", sa},
                        {"dynamic_da", da},
                        {"tiles_updated", result.tiles_updated()},
                        {"map_version", result.map_version()}};
  if (g.json) {
    PrintJson(out);
  } else {
    std::printf("job %s: %llu of %llu frames registered, map version %llu, %u tiles updated\n", f.job.c_str(),
                static_cast<unsigned long long>(result.frames_accepted()),
                static_cast<unsigned long long>(result.frames_total()),
                static_cast<unsigned long long>(result.map_version()), result.tiles_updated());
    std::printf("change regions: %zu reported, %zu at a true change; true changes: %zu (%zu observable), %zu found\n",
                m.regions, m.matched_regions, m.truths, m.observable_truths, m.matched_observable_truths);
    std::printf("region precision %.3f, recall %.3f\n", m.precision, m.recall);
    if (sa >= 0) std::printf("dynamic removal: SA %.4f (static points kept), DA %.4f (dynamic points removed)\n", sa, da);
  }
  return kExitOk;
}

}  // namespace

void AddChangesScoreCommand(CLI::App* changes, GlobalOptions& g, int* exit_code) {
  auto f = std::make_shared<ScoreFlags>();
  auto* c = changes->add_subcommand("score", "score a job's change report against simulator truth (changes.json)");
  c->add_option("--job", f->job, "a succeeded job id")->required();
  c->add_option("--truth", f->truth, "the simulated drive's changes.json (hdmapctl sim --scenario changed...)")
      ->required();
  c->callback([f, &g, exit_code] { *exit_code = RunScore(*f, g); });
}

}  // namespace hdmap::cli
