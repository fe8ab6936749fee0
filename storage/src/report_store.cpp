// SqliteReportStore: change reports (written by CommitJob) and the latest state of each region.
#include <cmath>

#include "engine.hpp"
#include "regions.hpp"
#include "store_factories.hpp"

namespace hdmap::storage {
namespace {

constexpr size_t kMaxCommentBytes = 4096;
constexpr size_t kMaxReviewerBytes = 256;

Status MapExists(sql::Connection& c, const std::string& map_id) {
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM maps WHERE map_id = ?1"));
  HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map_id).Step());
  if (!row) return Status::NotFound("map '" + map_id + "' not found");
  return Status::Ok();
}

Result<std::vector<ChangeRegion>> LoadSnapshots(sql::Connection& c, const std::string& report_id,
                                                const std::string& map_id) {
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string("SELECT ") + kRegionColumns +
                                                " FROM report_regions WHERE report_id = ?1 ORDER BY ord"));
  s.Bind(1, report_id);
  std::vector<ChangeRegion> out;
  while (true) {
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
    if (!row) break;
    HDMAP_ASSIGN_OR_RETURN(ChangeRegion r, ReadRegionColumns(s, 0));
    r.map_id = map_id;
    out.push_back(std::move(r));
  }
  return out;
}

constexpr const char* kReportSelect = "SELECT report_id, map_id, job_id, created_ns, summary_json FROM reports ";

ChangeReport ReadReportRow(const sql::Stmt& s) {
  ChangeReport r;
  r.report_id = s.Text(0);
  r.map_id = s.Text(1);
  r.job_id = s.Text(2);
  r.created_ns = s.Int(3);
  r.summary_json = s.Text(4);
  return r;
}

class SqliteReportStore final : public ReportStore {
 public:
  explicit SqliteReportStore(std::shared_ptr<Engine> e) : e_(std::move(e)) {}

  Result<std::vector<ChangeRegion>> ListRegions(const ReportFilter& f) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(f.map_id));
    if (f.bbox) {
      const core::Vec3& a = f.bbox->first;
      const core::Vec3& b = f.bbox->second;
      if (!std::isfinite(a.x()) || !std::isfinite(a.y()) || !std::isfinite(b.x()) || !std::isfinite(b.y())) {
        return Status::InvalidArgument("bbox: coordinates must be finite");
      }
      if (a.x() > b.x() || a.y() > b.y()) return Status::InvalidArgument("bbox: min > max");
    }
    if (!(f.min_confidence >= 0.0 && f.min_confidence <= 1.0)) {
      return Status::InvalidArgument("min_confidence: not in [0, 1]");
    }
    if (f.since_ns && f.until_ns && *f.since_ns > *f.until_ns) {
      return Status::InvalidArgument("since_ns: after until_ns");
    }
    auto check_enum = [](std::optional<int> v, int max, const char* field) -> Status {
      if (v && (*v < 0 || *v > max)) return Status::InvalidArgument(std::string(field) + ": unknown value");
      return Status::Ok();
    };
    HDMAP_RETURN_IF_ERROR(check_enum(f.type ? std::optional<int>(static_cast<int>(*f.type)) : std::nullopt, 2, "type"));
    HDMAP_RETURN_IF_ERROR(
        check_enum(f.state ? std::optional<int>(static_cast<int>(*f.state)) : std::nullopt, 1, "state"));
    HDMAP_RETURN_IF_ERROR(
        check_enum(f.review ? std::optional<int>(static_cast<int>(*f.review)) : std::nullopt, 2, "review"));
    std::vector<ChangeRegion> out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_RETURN_IF_ERROR(MapExists(c, f.map_id));
      HDMAP_ASSIGN_OR_RETURN(
          sql::Stmt s, c.Prepare(std::string("SELECT ") + kRegionColumns + ", " + kRegionStateColumns +
                                 " FROM regions WHERE map_id = ?1 "
                                 "AND ((max_x >= ?2 AND max_y >= ?3 AND min_x <= ?4 AND min_y <= ?5) OR ?2 IS NULL) "
                                 "AND (last_seen_ns >= ?6 OR ?6 IS NULL) AND (first_seen_ns <= ?7 OR ?7 IS NULL) "
                                 "AND (type = ?8 OR ?8 IS NULL) AND (state = ?9 OR ?9 IS NULL) "
                                 "AND (review = ?10 OR ?10 IS NULL) AND confidence >= ?11 "
                                 "AND (last_seen_ns < ?13 OR ?13 IS NULL OR (last_seen_ns = ?13 AND region_id > ?14)) "
                                 "ORDER BY last_seen_ns DESC, region_id LIMIT ?12"));
      s.Bind(1, f.map_id);
      if (f.bbox) {
        s.Bind(2, f.bbox->first.x()).Bind(3, f.bbox->first.y()).Bind(4, f.bbox->second.x()).Bind(5, f.bbox->second.y());
      }
      if (f.since_ns) s.Bind(6, *f.since_ns);
      if (f.until_ns) s.Bind(7, *f.until_ns);
      if (f.type) s.Bind(8, static_cast<int>(*f.type));
      if (f.state) s.Bind(9, static_cast<int>(*f.state));
      if (f.review) s.Bind(10, static_cast<int>(*f.review));
      s.Bind(11, f.min_confidence).Bind(12, ClampLimit(f.limit));
      if (f.after) s.Bind(13, f.after->first).Bind(14, f.after->second);
      while (true) {
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) break;
        HDMAP_ASSIGN_OR_RETURN(ChangeRegion r, ReadRegionColumns(s, 0));
        r.map_id = f.map_id;
        r.held_evidence = s.Blob(kRegionColumnCount);
        r.revision = s.UInt(kRegionColumnCount + 1);
        out.push_back(std::move(r));
      }
      return Status::Ok();
    }));
    return out;
  }

  Result<ChangeRegion> GetRegion(const std::string& map_id, const std::string& region_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("region_id", region_id));
    ChangeRegion out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare(std::string("SELECT ") + kRegionColumns + ", " + kRegionStateColumns +
                                       " FROM regions WHERE map_id = ?1 AND "
                                       "region_id = ?2"));
      HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map_id).Bind(2, region_id).Step());
      if (!row) {
        HDMAP_RETURN_IF_ERROR(MapExists(c, map_id));
        return Status::NotFound("region '" + region_id + "' of map '" + map_id + "' not found");
      }
      HDMAP_ASSIGN_OR_RETURN(out, ReadRegionColumns(s, 0));
      out.map_id = map_id;
      out.held_evidence = s.Blob(kRegionColumnCount);
      out.revision = s.UInt(kRegionColumnCount + 1);
      return Status::Ok();
    }));
    return out;
  }

  Result<std::vector<ChangeReport>> ListReports(const std::string& map_id, uint32_t limit) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    std::vector<ChangeReport> out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      HDMAP_RETURN_IF_ERROR(MapExists(c, map_id));
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                               c.Prepare(std::string(kReportSelect) + "WHERE map_id = ?1 ORDER BY created_ns DESC, "
                                                                      "map_version DESC LIMIT ?2"));
        s.Bind(1, map_id).Bind(2, ClampLimit(limit));
        while (true) {
          HDMAP_ASSIGN_OR_RETURN(bool row, s.Step());
          if (!row) break;
          out.push_back(ReadReportRow(s));
        }
      }
      for (ChangeReport& r : out) {
        HDMAP_ASSIGN_OR_RETURN(r.regions, LoadSnapshots(c, r.report_id, r.map_id));
      }
      return Status::Ok();
    }));
    return out;
  }

  Result<ChangeReport> GetReport(const std::string& report_id) override {
    HDMAP_RETURN_IF_ERROR(ValidateId("report_id", report_id));
    ChangeReport out;
    HDMAP_RETURN_IF_ERROR(e_->db().Read([&](sql::Connection& c) -> Status {
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(std::string(kReportSelect) + "WHERE report_id = ?1"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, report_id).Step());
        if (!row) return Status::NotFound("report '" + report_id + "' not found");
        out = ReadReportRow(s);
      }
      HDMAP_ASSIGN_OR_RETURN(out.regions, LoadSnapshots(c, out.report_id, out.map_id));
      return Status::Ok();
    }));
    return out;
  }

  Status Review(const std::string& map_id, const std::string& region_id, ReviewState decision,
                const std::string& comment, const std::string& reviewer) override {
    HDMAP_RETURN_IF_ERROR(ValidateMapId(map_id));
    HDMAP_RETURN_IF_ERROR(ValidateId("region_id", region_id));
    if (decision != ReviewState::kAccepted && decision != ReviewState::kRejected) {
      return Status::InvalidArgument("decision: must be accepted or rejected");
    }
    if (comment.size() > kMaxCommentBytes) return Status::InvalidArgument("comment: longer than 4096 bytes");
    if (reviewer.empty() || reviewer.size() > kMaxReviewerBytes) {
      return Status::InvalidArgument("reviewer: must be 1-256 bytes");
    }
    const int64_t now = e_->Now();
    return e_->db().Write([&](sql::Connection& c) -> Status {
      {
        HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT review, reviewer FROM regions WHERE map_id = ?1 AND "
                                                      "region_id = ?2"));
        HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map_id).Bind(2, region_id).Step());
        if (!row) {
          HDMAP_RETURN_IF_ERROR(MapExists(c, map_id));
          return Status::NotFound("region '" + region_id + "' of map '" + map_id + "' not found");
        }
        const auto current = static_cast<ReviewState>(s.Int(0));
        if (current != ReviewState::kPending) {
          return Status::FailedPrecondition("region '" + region_id + "' was already " +
                                            (current == ReviewState::kAccepted ? "accepted" : "rejected") + " by '" +
                                            s.Text(1) + "'");
        }
      }
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s,
                             c.Prepare("UPDATE regions SET review = ?3, review_comment = ?4, reviewer = ?5, "
                                       "reviewed_ns = ?6, updated_ns = ?6 WHERE map_id = ?1 AND "
                                       "region_id = ?2"));
      return s.Bind(1, map_id)
          .Bind(2, region_id)
          .Bind(3, static_cast<int>(decision))
          .Bind(4, comment)
          .Bind(5, reviewer)
          .Bind(6, now)
          .Run();
    });
  }

 private:
  std::shared_ptr<Engine> e_;
};

}  // namespace

std::shared_ptr<ReportStore> NewSqliteReportStore(std::shared_ptr<Engine> engine) {
  return std::make_shared<SqliteReportStore>(std::move(engine));
}

}  // namespace hdmap::storage
