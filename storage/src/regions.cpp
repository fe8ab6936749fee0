#include "regions.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "engine.hpp"

namespace hdmap::storage {

const char* const kRegionColumns =
    "region_id, type, min_x, min_y, min_z, max_x, max_y, max_z, volume_m3, confidence, centroid_lat_deg, "
    "centroid_lon_deg, tiles, supporting_frames, supporting_logs, state, review, review_comment, reviewer, "
    "job_ids, first_seen_ns, last_seen_ns";
const char* const kRegionStateColumns = "held_evidence, revision";

namespace {

constexpr size_t kMaxTextBytes = 64 * 1024;
constexpr size_t kMaxEvidenceBytes = 256u << 20;
constexpr size_t kMaxListItems = 1u << 20;

std::string JoinTiles(const std::vector<core::TileKey>& tiles) {
  std::string out;
  for (const core::TileKey& k : tiles) {
    if (!out.empty()) out.push_back(',');
    out += std::to_string(k.ix) + ":" + std::to_string(k.iy);
  }
  return out;
}

std::string JoinIds(const std::vector<std::string>& ids) {
  std::string out;
  for (const std::string& id : ids) {
    if (!out.empty()) out.push_back(',');
    out += id;
  }
  return out;
}

// Parses text this module wrote; a malformed value means the database was altered: DATA_LOSS.
Result<std::vector<core::TileKey>> SplitTiles(const std::string& text) {
  std::vector<core::TileKey> out;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t end = text.find(',', pos);
    if (end == std::string::npos) end = text.size();
    const std::string item = text.substr(pos, end - pos);
    const size_t colon = item.find(':');
    char* e1 = nullptr;
    char* e2 = nullptr;
    if (colon == std::string::npos) return Status::DataLoss("region tiles: malformed item '" + item + "'");
    const long ix = std::strtol(item.c_str(), &e1, 10);
    const long iy = std::strtol(item.c_str() + colon + 1, &e2, 10);
    if (e1 != item.c_str() + colon || *e2 != '\0')
      return Status::DataLoss("region tiles: malformed item '" + item + "'");
    out.push_back({static_cast<int32_t>(ix), static_cast<int32_t>(iy)});
    pos = end + 1;
  }
  return out;
}

std::vector<std::string> SplitIds(const std::string& text) {
  std::vector<std::string> out;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t end = text.find(',', pos);
    if (end == std::string::npos) end = text.size();
    out.push_back(text.substr(pos, end - pos));
    pos = end + 1;
  }
  return out;
}

bool Finite(const core::Vec3& v) { return std::isfinite(v.x()) && std::isfinite(v.y()) && std::isfinite(v.z()); }

Status ValidateRegion(const ChangeRegion& r, size_t index, const std::string& map_id) {
  const std::string f = "report.regions[" + std::to_string(index) + "].";
  if (!r.region_id.empty()) HDMAP_RETURN_IF_ERROR(ValidateId(f + "region_id", r.region_id));
  if (!r.map_id.empty() && r.map_id != map_id) {
    return Status::InvalidArgument(f + "map_id: '" + r.map_id + "' is not the commit's map '" + map_id + "'");
  }
  const int type = static_cast<int>(r.type), state = static_cast<int>(r.state), review = static_cast<int>(r.review);
  if (type < 0 || type > 2) return Status::InvalidArgument(f + "type: unknown value " + std::to_string(type));
  if (state < 0 || state > 1) return Status::InvalidArgument(f + "state: unknown value " + std::to_string(state));
  if (review < 0 || review > 2) return Status::InvalidArgument(f + "review: unknown value " + std::to_string(review));
  if (!Finite(r.bbox_min) || !Finite(r.bbox_max)) return Status::InvalidArgument(f + "bbox: not finite");
  if ((r.bbox_min.array() > r.bbox_max.array()).any()) return Status::InvalidArgument(f + "bbox: min > max");
  if (!std::isfinite(r.volume_m3) || r.volume_m3 < 0) return Status::InvalidArgument(f + "volume_m3: must be >= 0");
  if (!(r.confidence >= 0.0 && r.confidence <= 1.0)) return Status::InvalidArgument(f + "confidence: not in [0, 1]");
  if (!(r.centroid_lat_deg >= -90.0 && r.centroid_lat_deg <= 90.0)) {
    return Status::InvalidArgument(f + "centroid_lat_deg: not in [-90, 90]");
  }
  if (!(r.centroid_lon_deg >= -180.0 && r.centroid_lon_deg <= 180.0)) {
    return Status::InvalidArgument(f + "centroid_lon_deg: not in [-180, 180]");
  }
  if (r.tiles.size() > kMaxListItems) return Status::InvalidArgument(f + "tiles: too many");
  if (r.job_ids.size() > 4096) return Status::InvalidArgument(f + "job_ids: too many");
  for (const std::string& j : r.job_ids) HDMAP_RETURN_IF_ERROR(ValidateId(f + "job_ids", j));
  if (r.first_seen_ns > r.last_seen_ns) return Status::InvalidArgument(f + "first_seen_ns: after last_seen_ns");
  if (r.held_evidence.size() > kMaxEvidenceBytes) return Status::InvalidArgument(f + "held_evidence: too large");
  return Status::Ok();
}

// Binds the 22 region columns starting at parameter `first`.
void BindRegion(sql::Stmt& s, int first, const ChangeRegion& r) {
  const int i = first;
  s.Bind(i + 0, r.region_id).Bind(i + 1, static_cast<int>(r.type));
  s.Bind(i + 2, r.bbox_min.x()).Bind(i + 3, r.bbox_min.y()).Bind(i + 4, r.bbox_min.z());
  s.Bind(i + 5, r.bbox_max.x()).Bind(i + 6, r.bbox_max.y()).Bind(i + 7, r.bbox_max.z());
  s.Bind(i + 8, r.volume_m3).Bind(i + 9, r.confidence).Bind(i + 10, r.centroid_lat_deg);
  s.Bind(i + 11, r.centroid_lon_deg).Bind(i + 12, JoinTiles(r.tiles)).Bind(i + 13, r.supporting_frames);
  s.Bind(i + 14, r.supporting_logs).Bind(i + 15, static_cast<int>(r.state)).Bind(i + 16, static_cast<int>(r.review));
  s.Bind(i + 17, r.review_comment).Bind(i + 18, r.reviewer).Bind(i + 19, JoinIds(r.job_ids));
  s.Bind(i + 20, r.first_seen_ns).Bind(i + 21, r.last_seen_ns);
  static_assert(kRegionColumnCount == 22, "BindRegion binds every region column");
}

constexpr const char* kRegionPlaceholders = "?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?";

}  // namespace

Status ValidateReport(const ChangeReport& report, const std::string& map_id, const std::string& job_id) {
  if (!report.report_id.empty()) HDMAP_RETURN_IF_ERROR(ValidateId("report.report_id", report.report_id));
  if (!report.map_id.empty() && report.map_id != map_id) {
    return Status::InvalidArgument("report.map_id: '" + report.map_id + "' is not the commit's map '" + map_id + "'");
  }
  if (!report.job_id.empty() && report.job_id != job_id) {
    return Status::InvalidArgument("report.job_id: '" + report.job_id + "' is not the commit's job '" + job_id + "'");
  }
  if (report.summary_json.size() > kMaxTextBytes * 16) return Status::InvalidArgument("report.summary_json: too large");
  if (report.regions.size() > 100000) return Status::InvalidArgument("report.regions: too many");
  std::vector<std::string> ids;
  for (size_t i = 0; i < report.regions.size(); ++i) {
    HDMAP_RETURN_IF_ERROR(ValidateRegion(report.regions[i], i, map_id));
    if (!report.regions[i].region_id.empty()) ids.push_back(report.regions[i].region_id);
  }
  std::sort(ids.begin(), ids.end());
  auto dup = std::adjacent_find(ids.begin(), ids.end());
  if (dup != ids.end()) return Status::InvalidArgument("report.regions: region_id '" + *dup + "' appears twice");
  return Status::Ok();
}

Status CheckRegionGuard(sql::Connection& c, const std::string& map_id, const RegionGuard& guard) {
  HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT region_id, revision FROM regions WHERE map_id = ?1 AND "
                                                "revision > ?2 AND max_x >= ?3 AND max_y >= ?4 AND min_x <= ?5 AND "
                                                "min_y <= ?6 ORDER BY revision LIMIT 1"));
  s.Bind(1, map_id).Bind(2, guard.read_at_map_version).Bind(3, guard.min.x()).Bind(4, guard.min.y());
  HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(5, guard.max.x()).Bind(6, guard.max.y()).Step());
  if (!row) return Status::Ok();
  return Status(StatusCode::kAborted, "region '" + s.Text(0) + "' of map '" + map_id + "' was written at map version " +
                                          std::to_string(s.UInt(1)) + ", after this job read the regions (at " +
                                          std::to_string(guard.read_at_map_version) +
                                          "): re-read the regions and retry");
}

Status WriteReport(sql::Connection& c, ChangeReport report, const std::string& map_id, const std::string& job_id,
                   uint64_t map_version, int64_t now_ns, const RegionGuard* guard) {
  if (report.report_id.empty()) report.report_id = "rep:" + map_id + ":" + job_id;
  {
    HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT 1 FROM reports WHERE report_id = ?1"));
    HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, report.report_id).Step());
    if (row) return Status::AlreadyExists("report '" + report.report_id + "' already exists");
  }
  {
    HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("INSERT INTO reports(report_id, map_id, job_id, map_version, "
                                                  "created_ns, summary_json) VALUES (?1, ?2, ?3, ?4, ?5, ?6)"));
    HDMAP_RETURN_IF_ERROR(s.Bind(1, report.report_id)
                              .Bind(2, map_id)
                              .Bind(3, job_id)
                              .Bind(4, map_version)
                              .Bind(5, report.created_ns != 0 ? report.created_ns : now_ns)
                              .Bind(6, report.summary_json)
                              .Run());
  }
  const std::string upsert =
      std::string("INSERT INTO regions(map_id, ") + kRegionColumns +
      ", held_evidence, report_id, updated_ns, revision) VALUES (?, " + kRegionPlaceholders +
      ", ?, ?, ?, ?) ON CONFLICT(map_id, region_id) DO UPDATE SET type = excluded.type, "
      "min_x = excluded.min_x, min_y = excluded.min_y, min_z = excluded.min_z, "
      "max_x = excluded.max_x, max_y = excluded.max_y, max_z = excluded.max_z, "
      "volume_m3 = excluded.volume_m3, confidence = excluded.confidence, "
      "centroid_lat_deg = excluded.centroid_lat_deg, "
      "centroid_lon_deg = excluded.centroid_lon_deg, tiles = excluded.tiles, "
      "supporting_frames = excluded.supporting_frames, "
      "supporting_logs = excluded.supporting_logs, state = excluded.state, "
      "job_ids = excluded.job_ids, first_seen_ns = excluded.first_seen_ns, "
      "last_seen_ns = excluded.last_seen_ns, held_evidence = excluded.held_evidence, "
      "report_id = excluded.report_id, updated_ns = excluded.updated_ns, revision = excluded.revision";
  const std::string snapshot = std::string("INSERT INTO report_regions(report_id, ord, ") + kRegionColumns +
                               ") VALUES (?, ?, " + kRegionPlaceholders + ")";
  for (size_t i = 0; i < report.regions.size(); ++i) {
    ChangeRegion r = report.regions[i];
    if (r.region_id.empty()) r.region_id = "reg:" + std::to_string(map_version) + ":" + std::to_string(i);
    // The store owns reviews: keep the stored decision, or start pending.
    r.review = ReviewState::kPending;
    r.review_comment.clear();
    r.reviewer.clear();
    {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare("SELECT review, review_comment, reviewer, revision FROM regions "
                                                    "WHERE map_id = ?1 AND region_id = ?2"));
      HDMAP_ASSIGN_OR_RETURN(bool row, s.Bind(1, map_id).Bind(2, r.region_id).Step());
      if (row) {
        r.review = static_cast<ReviewState>(s.Int(0));
        r.review_comment = s.Text(1);
        r.reviewer = s.Text(2);
        if (guard && s.UInt(3) > guard->read_at_map_version) {
          return Status(StatusCode::kAborted,
                        "region '" + r.region_id + "' of map '" + map_id + "' was written at map version " +
                            std::to_string(s.UInt(3)) + ", after this job read it (at " +
                            std::to_string(guard->read_at_map_version) + "): re-read the regions and retry");
        }
      }
    }
    {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(upsert));
      s.Bind(1, map_id);
      BindRegion(s, 2, r);
      s.BindBlob(2 + kRegionColumnCount, r.held_evidence)
          .Bind(3 + kRegionColumnCount, report.report_id)
          .Bind(4 + kRegionColumnCount, now_ns)
          .Bind(5 + kRegionColumnCount, map_version);
      HDMAP_RETURN_IF_ERROR(s.Run());
    }
    {
      HDMAP_ASSIGN_OR_RETURN(sql::Stmt s, c.Prepare(snapshot));
      s.Bind(1, report.report_id).Bind(2, static_cast<int64_t>(i));
      BindRegion(s, 3, r);
      HDMAP_RETURN_IF_ERROR(s.Run());
    }
  }
  return Status::Ok();
}

Result<ChangeRegion> ReadRegionColumns(const sql::Stmt& s, int first) {
  ChangeRegion r;
  int i = first;
  r.region_id = s.Text(i++);
  r.type = static_cast<ChangeType>(s.Int(i++));
  const double x0 = s.Double(i++), y0 = s.Double(i++), z0 = s.Double(i++);
  const double x1 = s.Double(i++), y1 = s.Double(i++), z1 = s.Double(i++);
  r.bbox_min = core::Vec3(x0, y0, z0);
  r.bbox_max = core::Vec3(x1, y1, z1);
  r.volume_m3 = s.Double(i++);
  r.confidence = s.Double(i++);
  r.centroid_lat_deg = s.Double(i++);
  r.centroid_lon_deg = s.Double(i++);
  HDMAP_ASSIGN_OR_RETURN(r.tiles, SplitTiles(s.Text(i++)));
  r.supporting_frames = static_cast<uint32_t>(s.UInt(i++));
  r.supporting_logs = static_cast<uint32_t>(s.UInt(i++));
  r.state = static_cast<RegionState>(s.Int(i++));
  r.review = static_cast<ReviewState>(s.Int(i++));
  r.review_comment = s.Text(i++);
  r.reviewer = s.Text(i++);
  r.job_ids = SplitIds(s.Text(i++));
  r.first_seen_ns = s.Int(i++);
  r.last_seen_ns = s.Int(i++);
  return r;
}

}  // namespace hdmap::storage
