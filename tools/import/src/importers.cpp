#include "hdmap/tools/import/importers.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <ctime>
#include <filesystem>
#include <limits>
#include <optional>

#include "file_util.hpp"
#include "log_emit.hpp"

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using internal::JoinPath;

constexpr uint64_t kMaxTextFileBytes = 256ull << 20;
constexpr size_t kOxtsFields = 30;

std::string Parent(const std::string& p) {
  fs::path q = fs::path(p);
  if (!q.has_filename()) q = q.parent_path();  // "dir/" → "dir"
  return q.parent_path().string();
}

std::string BaseName(const std::string& p) {
  fs::path q = fs::path(p);
  if (!q.has_filename()) q = q.parent_path();
  return q.filename().string();
}

// Lines of a small text file, trimmed; blank lines skipped (kept count for messages).
Result<std::vector<std::pair<size_t, std::string>>> ReadLines(const std::string& path) {
  HDMAP_ASSIGN_OR_RETURN(std::string text, internal::ReadFileBounded(path, kMaxTextFileBytes));
  std::vector<std::pair<size_t, std::string>> out;
  size_t start = 0, line = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    ++line;
    std::string l = text.substr(start, end - start);
    while (!l.empty() && (l.back() == '\r' || l.back() == ' ' || l.back() == '\t')) l.pop_back();
    size_t b = 0;
    while (b < l.size() && (l[b] == ' ' || l[b] == '\t')) ++b;
    if (b < l.size()) out.emplace_back(line, l.substr(b));
    start = end + 1;
  }
  return out;
}

bool ParseNumber(std::string_view tok, double* v) {
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), *v);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size() && std::isfinite(*v);
}

std::vector<std::string_view> Tokens(std::string_view s) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t' || s[i] == '\r')) ++i;
    size_t j = i;
    while (j < s.size() && s[j] != ' ' && s[j] != '\t' && s[j] != '\r') ++j;
    if (j > i) out.push_back(s.substr(i, j - i));
    i = j;
  }
  return out;
}

// Timestamps file → one absolute time (ns) per line.
Result<std::vector<int64_t>> ReadTimestamps(const std::string& path, int64_t start_time_ns) {
  HDMAP_ASSIGN_OR_RETURN(auto lines, ReadLines(path));
  std::vector<int64_t> out;
  out.reserve(lines.size());
  for (const auto& [no, text] : lines) {
    bool absolute = false;
    auto t = ParseKittiTimestamp(text, &absolute);
    if (!t.ok()) return Status::InvalidArgument(path + ":" + std::to_string(no) + ": " + t.status().message());
    int64_t ns = *t;
    if (!absolute || ns < kAbsoluteTimeThresholdNs) ns += start_time_ns;
    if (!out.empty() && ns < out.back()) {
      return Status::InvalidArgument(path + ":" + std::to_string(no) + ": timestamp goes back in time");
    }
    out.push_back(ns);
  }
  return out;
}

std::vector<int64_t> EvenTimestamps(size_t n, int64_t start_ns, double rate_hz) {
  std::vector<int64_t> out(n);
  const double period_ns = 1e9 / rate_hz;
  for (size_t i = 0; i < n; ++i) out[i] = start_ns + static_cast<int64_t>(std::llround(period_ns * double(i)));
  return out;
}

Status CheckLogOptions(const ImportLogOptions& o) {
  if (!(o.rate_hz > 0) || !std::isfinite(o.rate_hz) || o.rate_hz > 1000) {
    return Status::InvalidArgument("rate_hz must be in (0, 1000]");
  }
  if (o.sensor_id.empty()) return Status::InvalidArgument("sensor id must not be empty");
  if (o.max_frames == 0 || o.max_frames < -1) return Status::InvalidArgument("max_frames must be -1 or > 0");
  return Status::Ok();
}

size_t Limit(size_t n, int64_t max_frames) {
  return max_frames < 0 ? n : std::min<size_t>(n, static_cast<size_t>(max_frames));
}

std::string ScanDirForVelodyne(const std::string& dir) {
  const std::string data = JoinPath(dir, "data");
  return internal::IsDirectory(data) ? data : dir;
}

hdmap::v1::GnssFixType FixFromPosMode(int posmode) {
  // OxTS NCOM position modes: 0 none, 1 search, 2 doppler, 3 SPS, 4 differential, 5 RTK float,
  // 6 RTK integer, 7 WAAS, 8 OmniSTAR (VBS), 9 OmniSTAR HP; others are taken as single fixes.
  switch (posmode) {
    case 0:
    case 1:
      return hdmap::v1::GNSS_FIX_NONE;
    case 4:
    case 7:
    case 8:
      return hdmap::v1::GNSS_FIX_DGPS;
    case 5:
    case 9:
      return hdmap::v1::GNSS_FIX_RTK_FLOAT;
    case 6:
      return hdmap::v1::GNSS_FIX_RTK_FIXED;
    default:
      return hdmap::v1::GNSS_FIX_SINGLE;
  }
}

Result<std::vector<double>> ReadOxtsRecord(const std::string& path) {
  HDMAP_ASSIGN_OR_RETURN(auto lines, ReadLines(path));
  if (lines.size() != 1) {
    return Status::InvalidArgument(path + ": expected one line of " + std::to_string(kOxtsFields) +
                                   " OXTS values, found " + std::to_string(lines.size()) + " lines");
  }
  const auto tok = Tokens(lines[0].second);
  if (tok.size() != kOxtsFields) {
    return Status::InvalidArgument(path + ": expected " + std::to_string(kOxtsFields) + " OXTS values, found " +
                                   std::to_string(tok.size()));
  }
  std::vector<double> v(kOxtsFields);
  for (size_t i = 0; i < kOxtsFields; ++i) {
    if (!ParseNumber(tok[i], &v[i])) {
      return Status::InvalidArgument(path + ": value " + std::to_string(i + 1) + " is not a finite number: '" +
                                     std::string(tok[i]) + "'");
    }
  }
  if (std::abs(v[0]) > 90 || std::abs(v[1]) > 180) {
    return Status::InvalidArgument(path + ": latitude/longitude out of range");
  }
  return v;
}

void FillOxts(const std::vector<double>& v, hdmap::v1::DriveLogFrame* f) {
  auto* g = f->mutable_gnss();
  g->set_latitude_deg(v[0]);
  g->set_longitude_deg(v[1]);
  g->set_height_m(v[2]);
  const double var = v[23] * v[23];
  for (int i = 0; i < 9; ++i) g->add_position_covariance(i % 4 == 0 ? var : 0.0);
  g->set_fix_type(FixFromPosMode(static_cast<int>(std::lround(v[27]))));
  const Eigen::Quaterniond q(core::RotationFromRpy(v[3], v[4], v[5]));
  auto* ins = f->mutable_ins();
  ins->set_qw(q.w());
  ins->set_qx(q.x());
  ins->set_qy(q.y());
  ins->set_qz(q.z());
  f->mutable_odometry()->set_speed_mps(v[8]);
  f->mutable_odometry()->set_yaw_rate_rps(v[22]);
}

}  // namespace

std::vector<float> AzimuthTimeOffsets(const std::vector<Eigen::Vector3f>& xyz, double sweep_s) {
  std::vector<float> out(xyz.size(), 0.0f);
  for (size_t i = 0; i < xyz.size(); ++i) {
    const auto& p = xyz[i];
    if (!p.allFinite()) continue;
    // atan2 ∈ (−π, π]: the sweep starts at +π (facing backward) and turns towards −π.
    double frac = (M_PI - std::atan2(static_cast<double>(p.y()), static_cast<double>(p.x()))) / (2.0 * M_PI);
    if (frac >= 1.0) frac = 0.0;
    out[i] = static_cast<float>(frac * sweep_s);
  }
  return out;
}

Result<int64_t> ParseKittiTimestamp(const std::string& text, bool* absolute) {
  int Y, M, D, h, m;
  char sep1, sep2, sp, c1, c2;
  double sec = 0;
  const std::string s = text;
  if (s.size() >= 19 && s[4] == '-' && s[7] == '-') {
    // YYYY-MM-DD HH:MM:SS[.fffffffff]
    int consumed = 0;
    if (std::sscanf(s.c_str(), "%4d%c%2d%c%2d%c%2d%c%2d%c%n", &Y, &sep1, &M, &sep2, &D, &sp, &h, &c1, &m, &c2,
                    &consumed) != 10 ||
        sep1 != '-' || sep2 != '-' || (sp != ' ' && sp != 'T') || c1 != ':' || c2 != ':') {
      return Status::InvalidArgument("not a timestamp: '" + s + "'");
    }
    const std::string rest = s.substr(static_cast<size_t>(consumed));
    // Seconds with up to 9 fraction digits, parsed as integers to keep nanoseconds exact.
    int64_t whole = 0, frac_ns = 0;
    size_t i = 0;
    while (i < rest.size() && std::isdigit(static_cast<unsigned char>(rest[i])) && i < 2)
      whole = whole * 10 + (rest[i++] - '0');
    if (i == 0) return Status::InvalidArgument("not a timestamp: '" + s + "'");
    if (i < rest.size() && rest[i] == '.') {
      ++i;
      int digits = 0;
      while (i < rest.size() && std::isdigit(static_cast<unsigned char>(rest[i]))) {
        if (digits < 9) frac_ns = frac_ns * 10 + (rest[i] - '0'), ++digits;
        ++i;
      }
      while (digits++ < 9) frac_ns *= 10;
    }
    if (i != rest.size()) return Status::InvalidArgument("not a timestamp: '" + s + "'");
    if (M < 1 || M > 12 || D < 1 || D > 31 || h > 23 || m > 59 || whole > 60 || Y < 1970 || Y > 2099) {
      return Status::InvalidArgument("timestamp out of range: '" + s + "'");
    }
    std::tm tm{};
    tm.tm_year = Y - 1900;
    tm.tm_mon = M - 1;
    tm.tm_mday = D;
    tm.tm_hour = h;
    tm.tm_min = m;
    tm.tm_sec = static_cast<int>(whole);
    const time_t t = timegm(&tm);
    *absolute = true;
    return static_cast<int64_t>(t) * 1000000000LL + frac_ns;
  }
  if (!ParseNumber(s, &sec) || sec < 0 || sec > 4.1e9) {
    return Status::InvalidArgument("not a timestamp (date or seconds): '" + s + "'");
  }
  *absolute = sec * 1e9 >= static_cast<double>(kAbsoluteTimeThresholdNs);
  return static_cast<int64_t>(std::llround(sec * 1e9));
}

Result<ImportSummary> ImportKitti(const KittiImportOptions& o, const std::string& out_log) {
  HDMAP_RETURN_IF_ERROR(CheckLogOptions(o.log));
  const bool raw = !o.oxts_dir.empty();
  if (raw == !o.poses_file.empty()) {
    return Status::InvalidArgument("give either an OXTS folder (KITTI raw) or a poses file (KITTI odometry)");
  }
  if (o.velodyne_dir.empty()) return Status::InvalidArgument("no velodyne folder given");
  if (!internal::IsDirectory(o.velodyne_dir)) return Status::NotFound("no such velodyne folder: " + o.velodyne_dir);
  ImportSummary sum;
  sum.layout = raw ? "kitti-raw" : "kitti-odometry";
  sum.log_path = out_log;

  const std::string scan_dir = ScanDirForVelodyne(o.velodyne_dir);
  HDMAP_ASSIGN_OR_RETURN(std::vector<std::string> scans, internal::ListFiles(scan_dir, ".bin"));
  if (scans.empty()) return Status::NotFound(scan_dir + ": no .bin scans");

  // The folder around the scans: velodyne_points (raw: the scans are in its data/) or sequences/NN
  // (odometry: the parent of velodyne/).
  const std::string velo_root = BaseName(scan_dir) == "data" ? Parent(scan_dir) : scan_dir;
  const std::string seq_dir = raw ? "" : Parent(velo_root);

  // Extrinsics and poses.
  core::Pose T_vehicle_sensor = core::Pose::Identity();
  std::vector<std::string> oxts_files;
  std::string oxts_dir;
  std::vector<StampedPose> poses;
  core::Pose Tr = core::Pose::Identity();
  if (raw) {
    if (!internal::IsDirectory(o.oxts_dir)) return Status::NotFound("no such OXTS folder: " + o.oxts_dir);
    oxts_dir = ScanDirForVelodyne(o.oxts_dir);
    HDMAP_ASSIGN_OR_RETURN(oxts_files, internal::ListFiles(oxts_dir, ".txt"));
    if (oxts_files.size() != scans.size()) {
      return Status::InvalidArgument(std::to_string(scans.size()) + " scans in " + scan_dir + " but " +
                                     std::to_string(oxts_files.size()) + " OXTS records in " + oxts_dir);
    }
    std::string calib = o.calib_file;
    if (calib.empty()) {
      // velodyne_points's parent is the drive folder; its parent the date folder with the calibration.
      const std::string drive = Parent(velo_root);
      for (const std::string& c :
           {JoinPath(Parent(drive), "calib_imu_to_velo.txt"), JoinPath(drive, "calib_imu_to_velo.txt")}) {
        if (internal::IsRegularFile(c)) {
          calib = c;
          break;
        }
      }
      if (calib.empty()) {
        return Status::NotFound("no calib_imu_to_velo.txt beside the drive (looked in " + Parent(drive) + " and " +
                                drive + "); pass the calibration file");
      }
      sum.notes.push_back("calibration: " + calib);
    }
    HDMAP_ASSIGN_OR_RETURN(core::Pose T_velo_imu, ReadKittiImuToVelo(calib));
    T_vehicle_sensor = T_velo_imu.inverse();
  } else {
    HDMAP_ASSIGN_OR_RETURN(poses, ReadKittiPoses(o.poses_file));
    if (poses.size() != scans.size()) {
      return Status::InvalidArgument(std::to_string(scans.size()) + " scans in " + scan_dir + " but " +
                                     std::to_string(poses.size()) + " poses in " + o.poses_file);
    }
    std::string calib = o.calib_file;
    if (calib.empty()) {
      calib = JoinPath(seq_dir, "calib.txt");
      if (!internal::IsRegularFile(calib)) {
        return Status::NotFound("no calib.txt in " + seq_dir + " (the velodyne-to-cam0 Tr); pass the calibration file");
      }
      sum.notes.push_back("calibration: " + calib);
    }
    HDMAP_ASSIGN_OR_RETURN(Tr, ReadKittiOdometryCalib(calib));
  }

  // Timestamps.
  std::string ts_file = o.timestamps_file;
  if (ts_file.empty()) {
    const std::vector<std::string> candidates =
        raw ? std::vector<std::string>{JoinPath(velo_root, "timestamps.txt")}
            : std::vector<std::string>{JoinPath(seq_dir, "times.txt"), JoinPath(seq_dir, "timestamps.txt")};
    for (const auto& c : candidates) {
      if (internal::IsRegularFile(c)) {
        ts_file = c;
        break;
      }
    }
  }
  std::vector<int64_t> times;
  if (!ts_file.empty()) {
    HDMAP_ASSIGN_OR_RETURN(times, ReadTimestamps(ts_file, o.log.start_time_ns));
    if (times.size() != scans.size()) {
      return Status::InvalidArgument(std::to_string(scans.size()) + " scans but " + std::to_string(times.size()) +
                                     " timestamps in " + ts_file);
    }
    sum.notes.push_back("timestamps: " + ts_file);
  } else {
    times = EvenTimestamps(scans.size(), o.log.start_time_ns, o.log.rate_hz);
    sum.notes.push_back("no timestamps file: frames 1/" + internal::FormatDouble(o.log.rate_hz) + " s apart");
  }

  // Per-point times: the frame timestamp becomes the sweep start and each point's offset its place
  // in the sweep. KITTI's timestamps.txt (and so the OXTS record) is for mid-sweep on raw scans.
  const bool azimuth = o.log.point_times == PointTimes::kAzimuth || (raw && o.log.point_times == PointTimes::kAuto);
  std::vector<int64_t> frame_times = times;
  std::vector<double> sweep_s(scans.size(), 1.0 / o.log.rate_hz);
  int64_t gnss_offset_ns = 0;
  if (azimuth) {
    const std::string start_file = JoinPath(velo_root, "timestamps_start.txt");
    const std::string end_file = JoinPath(velo_root, "timestamps_end.txt");
    if (raw && internal::IsRegularFile(start_file) && internal::IsRegularFile(end_file)) {
      HDMAP_ASSIGN_OR_RETURN(std::vector<int64_t> starts, ReadTimestamps(start_file, o.log.start_time_ns));
      HDMAP_ASSIGN_OR_RETURN(std::vector<int64_t> ends, ReadTimestamps(end_file, o.log.start_time_ns));
      if (starts.size() != scans.size() || ends.size() != scans.size()) {
        return Status::InvalidArgument(std::to_string(scans.size()) + " scans but " + std::to_string(starts.size()) +
                                       " sweep starts in " + start_file + " and " + std::to_string(ends.size()) +
                                       " sweep ends in " + end_file);
      }
      for (size_t i = 0; i < scans.size(); ++i) {
        const double d = static_cast<double>(ends[i] - starts[i]) * 1e-9;
        if (!(d > 0 && d <= 1.0)) {
          return Status::InvalidArgument(end_file + ":" + std::to_string(i + 1) + ": sweep " + std::to_string(i) +
                                         " lasts " + internal::FormatDouble(d) + " s (must be in (0, 1])");
        }
        sweep_s[i] = d;
      }
      frame_times = std::move(starts);
      sum.notes.push_back("sweeps: " + start_file + " to timestamps_end.txt");
    } else {
      const int64_t half = raw ? static_cast<int64_t>(std::llround(0.5e9 / o.log.rate_hz)) : 0;
      for (auto& t : frame_times) t -= half;
      sum.notes.push_back("sweeps: 1/" + internal::FormatDouble(o.log.rate_hz) + " s" +
                          (raw ? ", centred on the timestamps" : " from the timestamps"));
    }
    if (raw) {
      std::vector<int64_t> d(times.size());
      for (size_t i = 0; i < times.size(); ++i) d[i] = times[i] - frame_times[i];
      std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
      gnss_offset_ns = d[d.size() / 2];
    }
    sum.point_times = "azimuth";
  } else {
    sum.point_times = "none";
  }

  hdmap::v1::DriveLogHeader header =
      internal::MakeImportHeader(o.log, out_log, "Velodyne HDL-64E", 64, T_vehicle_sensor);
  header.set_start_time_ns(frame_times.front());
  header.set_lidar_gnss_time_offset_ns(gnss_offset_ns);
  if (raw) {
    internal::SetTransform(core::Pose::Identity(), header.mutable_t_vehicle_gnss());
    header.set_source("kitti raw " + BaseName(Parent(velo_root)));
  } else {
    header.set_local_frame("kitti_odometry_velo0");
    header.set_source("kitti odometry " + BaseName(seq_dir) + " poses " + o.poses_file);
    sum.local_frame = header.local_frame();
  }
  HDMAP_ASSIGN_OR_RETURN(auto emitter, internal::LogEmitter::Open(out_log, header, o.log));

  const core::Pose Tr_inv = Tr.inverse();
  const size_t n = Limit(scans.size(), o.log.max_frames);
  storage::LidarScan scan;
  CloudReadOptions ro;
  ro.bin_fields = BinFields::kXyzi;
  for (size_t i = 0; i < n; ++i) {
    const std::string scan_path = JoinPath(scan_dir, scans[i]);
    HDMAP_ASSIGN_OR_RETURN(Cloud c, ReadCloud(scan_path, ro));
    internal::ScanFromCloud(std::move(c), &scan);
    scan.time_offset = azimuth ? AzimuthTimeOffsets(scan.xyz, sweep_s[i]) : std::vector<float>();
    hdmap::v1::DriveLogFrame f;
    f.set_sensor_id(o.log.sensor_id);
    f.set_timestamp_ns(frame_times[i]);
    HDMAP_ASSIGN_OR_RETURN(const size_t kept, internal::PackScan(&scan, &f, &sum.dropped_points));
    if (kept == 0) return Status::InvalidArgument(scan_path + ": no finite points");
    if (raw) {
      HDMAP_ASSIGN_OR_RETURN(std::vector<double> rec, ReadOxtsRecord(JoinPath(oxts_dir, oxts_files[i])));
      FillOxts(rec, &f);
    } else {
      internal::SetTransform(Tr_inv * poses[i].T * Tr, f.mutable_t_local_vehicle());
    }
    HDMAP_RETURN_IF_ERROR(emitter->Emit(&f, scan_path));
    sum.points += kept;
  }
  HDMAP_RETURN_IF_ERROR(emitter->Close());
  sum.frames = n;
  sum.intensity = true;
  sum.first_timestamp_ns = frame_times.front();
  sum.last_timestamp_ns = frame_times[n - 1];
  return sum;
}

Result<ImportSummary> ImportSequence(const SequenceImportOptions& o, const std::string& out_log) {
  HDMAP_RETURN_IF_ERROR(CheckLogOptions(o.log));
  if (o.clouds_dir.empty()) return Status::InvalidArgument("no clouds folder given");
  if (!internal::IsDirectory(o.clouds_dir)) return Status::NotFound("no such clouds folder: " + o.clouds_dir);
  HDMAP_ASSIGN_OR_RETURN(std::vector<std::string> pcd, internal::ListFiles(o.clouds_dir, ".pcd"));
  HDMAP_ASSIGN_OR_RETURN(std::vector<std::string> ply, internal::ListFiles(o.clouds_dir, ".ply"));
  HDMAP_ASSIGN_OR_RETURN(std::vector<std::string> bin, internal::ListFiles(o.clouds_dir, ".bin"));
  std::vector<std::string> clouds = pcd;
  clouds.insert(clouds.end(), ply.begin(), ply.end());
  clouds.insert(clouds.end(), bin.begin(), bin.end());
  std::sort(clouds.begin(), clouds.end(), internal::NaturalLess);
  if (clouds.empty()) return Status::NotFound(o.clouds_dir + ": no .pcd, .ply or .bin clouds");
  if (o.format == PoseFormat::kKitti) return Status::InvalidArgument("sequence poses must be TUM or CSV");
  HDMAP_ASSIGN_OR_RETURN(std::vector<StampedPose> poses, ReadPoseFile(o.poses_file, o.format));
  if (poses.size() != clouds.size()) {
    return Status::InvalidArgument(std::to_string(clouds.size()) + " clouds in " + o.clouds_dir + " but " +
                                   std::to_string(poses.size()) + " poses in " + o.poses_file);
  }
  ImportSummary sum;
  sum.layout = "sequence";
  sum.log_path = out_log;
  std::vector<int64_t> times;
  if (poses.front().has_time) {
    const bool absolute = poses.front().t_ns >= kAbsoluteTimeThresholdNs;
    for (const auto& p : poses) times.push_back(p.t_ns + (absolute ? 0 : o.log.start_time_ns));
    if (!absolute) sum.notes.push_back("pose timestamps are relative: added to the start time");
  } else {
    times = EvenTimestamps(poses.size(), o.log.start_time_ns, o.log.rate_hz);
    sum.notes.push_back("poses carry no timestamps: frames 1/" + internal::FormatDouble(o.log.rate_hz) + " s apart");
  }
  hdmap::v1::DriveLogHeader header = internal::MakeImportHeader(o.log, out_log, "unknown", 0, o.T_vehicle_sensor);
  header.set_start_time_ns(times.front());
  header.set_local_frame(o.local_frame.empty() ? "sequence:" + BaseName(o.poses_file) : o.local_frame);
  header.set_source("sequence " + o.clouds_dir + " poses " + o.poses_file);
  sum.local_frame = header.local_frame();
  HDMAP_ASSIGN_OR_RETURN(auto emitter, internal::LogEmitter::Open(out_log, header, o.log));

  const core::Pose T_sensor_vehicle = o.T_vehicle_sensor.inverse();
  const size_t n = Limit(clouds.size(), o.log.max_frames);
  size_t ambiguous_count = 0, timed = 0, with_intensity = 0, with_rings = 0;
  storage::LidarScan scan;
  CloudReadOptions ro;
  ro.bin_fields = o.bin_fields;
  for (size_t i = 0; i < n; ++i) {
    const std::string path = JoinPath(o.clouds_dir, clouds[i]);
    HDMAP_ASSIGN_OR_RETURN(Cloud c, ReadCloud(path, ro));
    if (internal::Lower(fs::path(path).extension().string()) == ".bin") {
      if (!c.note.empty() && ambiguous_count++ == 0) sum.notes.push_back(c.note);
    } else if (!c.note.empty() && i == 0) {
      sum.notes.push_back(c.note);
    }
    std::vector<double> times_s = std::move(c.time_s);
    internal::ScanFromCloud(std::move(c), &scan);
    if (o.log.point_times == PointTimes::kAzimuth) {
      scan.time_offset = AzimuthTimeOffsets(scan.xyz, 1.0 / o.log.rate_hz);
    } else if (o.log.point_times == PointTimes::kAuto && !times_s.empty()) {
      double t0 = std::numeric_limits<double>::infinity();
      for (double t : times_s) t0 = std::isfinite(t) ? std::min(t0, t) : t0;
      scan.time_offset.resize(times_s.size());
      for (size_t k = 0; k < times_s.size(); ++k) scan.time_offset[k] = static_cast<float>(times_s[k] - t0);
    }
    timed += !scan.time_offset.empty();
    with_intensity += !scan.intensity.empty();
    with_rings += !scan.ring.empty();
    hdmap::v1::DriveLogFrame f;
    f.set_sensor_id(o.log.sensor_id);
    f.set_timestamp_ns(times[i]);
    HDMAP_ASSIGN_OR_RETURN(const size_t kept, internal::PackScan(&scan, &f, &sum.dropped_points));
    if (kept == 0) return Status::InvalidArgument(path + ": no finite points");
    const core::Pose T_local_vehicle = o.poses_are_sensor ? poses[i].T * T_sensor_vehicle : poses[i].T;
    internal::SetTransform(T_local_vehicle, f.mutable_t_local_vehicle());
    HDMAP_RETURN_IF_ERROR(emitter->Emit(&f, path));
    sum.points += kept;
  }
  sum.point_times = o.log.point_times == PointTimes::kAzimuth ? "azimuth" : timed > 0 ? "field" : "none";
  if (timed > 0 && timed < n) {
    sum.notes.push_back(std::to_string(n - timed) + " of " + std::to_string(n) + " clouds have no time field");
  }
  sum.intensity = with_intensity > 0;
  sum.rings = with_rings > 0;
  if (ambiguous_count > 1) {
    sum.notes.push_back(std::to_string(ambiguous_count) + " .bin files fit both layouts (x y z i assumed)");
  }
  HDMAP_RETURN_IF_ERROR(emitter->Close());
  sum.frames = n;
  sum.first_timestamp_ns = times.front();
  sum.last_timestamp_ns = times[n - 1];
  return sum;
}

}  // namespace hdmap::tools
