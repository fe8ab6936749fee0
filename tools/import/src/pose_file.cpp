#include "hdmap/tools/import/pose_file.hpp"

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <map>
#include <optional>
#include <sstream>

#include "file_util.hpp"

namespace hdmap::tools {
namespace {

constexpr uint64_t kMaxPoseFileBytes = 1ull << 30;

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t' || s.front() == '\r')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r')) s.remove_suffix(1);
  return s;
}

bool ParseDouble(std::string_view tok, double* v) {
  tok = Trim(tok);
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), *v);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size() && std::isfinite(*v);
}

bool ParseInt64(std::string_view tok, int64_t* v) {
  tok = Trim(tok);
  if (!tok.empty() && tok.front() == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), *v);
  return r.ec == std::errc() && r.ptr == tok.data() + tok.size();
}

std::vector<std::string_view> SplitWhitespace(std::string_view s) {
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

std::vector<std::string_view> SplitChar(std::string_view s, char sep) {
  std::vector<std::string_view> out;
  size_t start = 0;
  for (size_t i = 0; i <= s.size(); ++i) {
    if (i == s.size() || s[i] == sep) {
      out.push_back(s.substr(start, i - start));
      start = i + 1;
    }
  }
  return out;
}

// Calls fn(line_number, content) for each non-blank line with comments ('#' to the end) removed.
template <typename Fn>
Status ForEachLine(const std::string& path, Fn fn) {
  HDMAP_ASSIGN_OR_RETURN(std::string text, internal::ReadFileBounded(path, kMaxPoseFileBytes));
  size_t start = 0, line = 0;
  while (start < text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    ++line;
    std::string_view l(text.data() + start, end - start);
    const size_t hash = l.find('#');
    if (hash != std::string_view::npos) l = l.substr(0, hash);
    l = Trim(l);
    if (!l.empty()) HDMAP_RETURN_IF_ERROR(fn(line, l));
    start = end + 1;
  }
  return Status::Ok();
}

Status LineError(const std::string& path, size_t line, const std::string& what) {
  return Status::InvalidArgument(path + ":" + std::to_string(line) + ": " + what);
}

Result<core::Pose> PoseFrom3x4(const double* m, const std::string& path, size_t line) {
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R(r, c) = m[r * 4 + c];
    t[r] = m[r * 4 + 3];
  }
  const double det = R.determinant();
  if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-3) ||
      !(std::abs(det - 1) < 1e-3)) {
    return LineError(path, line, "the 3x3 part is not a rotation (|R^T R - I| or |det R - 1| above 1e-3)");
  }
  core::Pose T = core::Pose::Identity();
  T.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
  T.translation() = t;
  return T;
}

Status CheckMonotonic(const std::vector<StampedPose>& poses, const std::string& path, size_t line) {
  if (poses.size() >= 2 && poses.back().has_time && poses[poses.size() - 2].t_ns > poses.back().t_ns) {
    return LineError(path, line, "timestamp goes back in time");
  }
  return Status::Ok();
}

int64_t SecondsToNs(double s) { return static_cast<int64_t>(std::llround(s * 1e9)); }

}  // namespace

Result<PoseFormat> ParsePoseFormat(const std::string& name) {
  const std::string n = internal::Lower(name);
  if (n == "tum") return PoseFormat::kTum;
  if (n == "csv") return PoseFormat::kCsv;
  if (n == "kitti") return PoseFormat::kKitti;
  return Status::InvalidArgument("unknown pose format '" + name + "' (use tum, csv or kitti)");
}

Result<core::Pose> PoseFromQuaternion(double x, double y, double z, double qx, double qy, double qz, double qw,
                                      double tolerance) {
  for (double v : {x, y, z, qx, qy, qz, qw}) {
    if (!std::isfinite(v)) return Status::InvalidArgument("pose value is not finite");
  }
  Eigen::Quaterniond q(qw, qx, qy, qz);
  const double n = q.norm();
  if (!(std::abs(n - 1.0) <= tolerance)) {
    char buf[96];
    std::snprintf(buf, sizeof(buf), "not a unit quaternion (norm %.6g)", n);
    return Status::InvalidArgument(buf);
  }
  core::Pose T = core::Pose::Identity();
  T.linear() = q.normalized().toRotationMatrix();
  T.translation() = core::Vec3(x, y, z);
  return T;
}

Result<std::vector<StampedPose>> ReadTumPoses(const std::string& path) {
  std::vector<StampedPose> out;
  HDMAP_RETURN_IF_ERROR(ForEachLine(path, [&](size_t line, std::string_view l) -> Status {
    const auto tok = SplitWhitespace(l);
    if (tok.size() != 8) {
      return LineError(path, line,
                       "expected 8 fields 'timestamp tx ty tz qx qy qz qw', found " + std::to_string(tok.size()));
    }
    double v[8];
    for (int i = 0; i < 8; ++i) {
      if (!ParseDouble(tok[static_cast<size_t>(i)], &v[i])) {
        return LineError(path, line, "not a finite number: '" + std::string(tok[static_cast<size_t>(i)]) + "'");
      }
    }
    auto T = PoseFromQuaternion(v[1], v[2], v[3], v[4], v[5], v[6], v[7]);
    if (!T.ok()) return LineError(path, line, T.status().message());
    StampedPose p;
    p.has_time = true;
    p.t_s = v[0];
    p.t_ns = SecondsToNs(v[0]);
    p.T = *T;
    out.push_back(p);
    return CheckMonotonic(out, path, line);
  }));
  if (out.empty()) return Status::InvalidArgument(path + ": no poses");
  return out;
}

Result<std::vector<StampedPose>> ReadCsvPoses(const std::string& path) {
  std::vector<StampedPose> out;
  std::map<std::string, size_t> col;
  size_t ncols = 0;
  bool have_header = false, use_quat = false;
  std::string time_col;
  HDMAP_RETURN_IF_ERROR(ForEachLine(path, [&](size_t line, std::string_view l) -> Status {
    const auto fields = SplitChar(l, ',');
    if (!have_header) {
      for (size_t i = 0; i < fields.size(); ++i) {
        std::string name = internal::Lower(std::string(Trim(fields[i])));
        if (name.empty()) continue;
        if (!col.emplace(name, i).second) return LineError(path, line, "column '" + name + "' appears twice");
      }
      ncols = fields.size();
      for (const char* c : {"x", "y", "z"}) {
        if (!col.count(c)) return LineError(path, line, "header has no column '" + std::string(c) + "'");
      }
      const bool quat = col.count("qx") && col.count("qy") && col.count("qz") && col.count("qw");
      const bool rpy = col.count("roll") && col.count("pitch") && col.count("yaw");
      if (!quat && !rpy) return LineError(path, line, "header needs qx,qy,qz,qw or roll,pitch,yaw columns");
      use_quat = quat;
      for (const char* c : {"timestamp_ns", "timestamp", "t", "time"}) {
        if (col.count(c)) {
          time_col = c;
          break;
        }
      }
      have_header = true;
      return Status::Ok();
    }
    if (fields.size() != ncols) {
      return LineError(
          path, line,
          "expected " + std::to_string(ncols) + " fields (as the header), found " + std::to_string(fields.size()));
    }
    auto get = [&](const char* name, double* v) -> Status {
      const std::string_view f = fields[col.at(name)];
      if (!ParseDouble(f, v))
        return LineError(path, line, std::string(name) + ": not a finite number: '" + std::string(Trim(f)) + "'");
      return Status::Ok();
    };
    double x, y, z;
    HDMAP_RETURN_IF_ERROR(get("x", &x));
    HDMAP_RETURN_IF_ERROR(get("y", &y));
    HDMAP_RETURN_IF_ERROR(get("z", &z));
    StampedPose p;
    if (use_quat) {
      double qx, qy, qz, qw;
      HDMAP_RETURN_IF_ERROR(get("qx", &qx));
      HDMAP_RETURN_IF_ERROR(get("qy", &qy));
      HDMAP_RETURN_IF_ERROR(get("qz", &qz));
      HDMAP_RETURN_IF_ERROR(get("qw", &qw));
      auto T = PoseFromQuaternion(x, y, z, qx, qy, qz, qw);
      if (!T.ok()) return LineError(path, line, T.status().message());
      p.T = *T;
    } else {
      double r, pi, ya;
      HDMAP_RETURN_IF_ERROR(get("roll", &r));
      HDMAP_RETURN_IF_ERROR(get("pitch", &pi));
      HDMAP_RETURN_IF_ERROR(get("yaw", &ya));
      p.T = core::PoseFromXyzRpy(x, y, z, r, pi, ya);
    }
    if (!time_col.empty()) {
      p.has_time = true;
      const std::string_view f = fields[col.at(time_col)];
      if (time_col == "timestamp_ns") {
        if (!ParseInt64(f, &p.t_ns))
          return LineError(path, line, "timestamp_ns: not an integer: '" + std::string(Trim(f)) + "'");
        p.t_s = static_cast<double>(p.t_ns) * 1e-9;
      } else {
        if (!ParseDouble(f, &p.t_s))
          return LineError(path, line, time_col + ": not a finite number: '" + std::string(Trim(f)) + "'");
        p.t_ns = SecondsToNs(p.t_s);
      }
    }
    out.push_back(p);
    return CheckMonotonic(out, path, line);
  }));
  if (!have_header) return Status::InvalidArgument(path + ": empty CSV (no header row)");
  if (out.empty()) return Status::InvalidArgument(path + ": no poses after the header");
  return out;
}

Result<std::vector<StampedPose>> ReadKittiPoses(const std::string& path) {
  std::vector<StampedPose> out;
  HDMAP_RETURN_IF_ERROR(ForEachLine(path, [&](size_t line, std::string_view l) -> Status {
    const auto tok = SplitWhitespace(l);
    if (tok.size() != 12) {
      return LineError(path, line, "expected 12 numbers (a 3x4 row-major matrix), found " + std::to_string(tok.size()));
    }
    double m[12];
    for (size_t i = 0; i < 12; ++i) {
      if (!ParseDouble(tok[i], &m[i]))
        return LineError(path, line, "not a finite number: '" + std::string(tok[i]) + "'");
    }
    HDMAP_ASSIGN_OR_RETURN(core::Pose T, PoseFrom3x4(m, path, line));
    StampedPose p;
    p.T = T;
    out.push_back(p);
    return Status::Ok();
  }));
  if (out.empty()) return Status::InvalidArgument(path + ": no poses");
  return out;
}

Result<std::vector<StampedPose>> ReadPoseFile(const std::string& path, PoseFormat format) {
  switch (format) {
    case PoseFormat::kTum:
      return ReadTumPoses(path);
    case PoseFormat::kCsv:
      return ReadCsvPoses(path);
    case PoseFormat::kKitti:
      return ReadKittiPoses(path);
  }
  return Status::InvalidArgument("unknown pose format");
}

Result<core::Pose> ReadKittiOdometryCalib(const std::string& path) {
  std::optional<core::Pose> tr;
  HDMAP_RETURN_IF_ERROR(ForEachLine(path, [&](size_t line, std::string_view l) -> Status {
    const size_t colon = l.find(':');
    if (colon == std::string_view::npos) return LineError(path, line, "expected 'NAME: numbers'");
    if (Trim(l.substr(0, colon)) != "Tr") return Status::Ok();
    const auto tok = SplitWhitespace(l.substr(colon + 1));
    if (tok.size() != 12) return LineError(path, line, "Tr: expected 12 numbers, found " + std::to_string(tok.size()));
    double m[12];
    for (size_t i = 0; i < 12; ++i) {
      if (!ParseDouble(tok[i], &m[i]))
        return LineError(path, line, "not a finite number: '" + std::string(tok[i]) + "'");
    }
    if (tr) return LineError(path, line, "Tr appears twice");
    HDMAP_ASSIGN_OR_RETURN(core::Pose T, PoseFrom3x4(m, path, line));
    tr = T;
    return Status::Ok();
  }));
  if (!tr) return Status::InvalidArgument(path + ": no 'Tr:' line (velodyne to cam0)");
  return *tr;
}

Result<core::Pose> ReadKittiImuToVelo(const std::string& path) {
  std::optional<std::vector<double>> R, T;
  HDMAP_RETURN_IF_ERROR(ForEachLine(path, [&](size_t line, std::string_view l) -> Status {
    const size_t colon = l.find(':');
    if (colon == std::string_view::npos) return LineError(path, line, "expected 'NAME: values'");
    const std::string_view name = Trim(l.substr(0, colon));
    if (name != "R" && name != "T") return Status::Ok();  // calib_time etc.
    const auto tok = SplitWhitespace(l.substr(colon + 1));
    const size_t want = name == "R" ? 9 : 3;
    if (tok.size() != want) {
      return LineError(
          path, line,
          std::string(name) + ": expected " + std::to_string(want) + " numbers, found " + std::to_string(tok.size()));
    }
    std::vector<double> v(want);
    for (size_t i = 0; i < want; ++i) {
      if (!ParseDouble(tok[i], &v[i]))
        return LineError(path, line, "not a finite number: '" + std::string(tok[i]) + "'");
    }
    (name == "R" ? R : T) = v;
    return Status::Ok();
  }));
  if (!R || !T) return Status::InvalidArgument(path + ": needs 'R:' (9 numbers) and 'T:' (3 numbers) lines");
  const double m[12] = {(*R)[0], (*R)[1], (*R)[2], (*T)[0], (*R)[3], (*R)[4],
                        (*R)[5], (*T)[1], (*R)[6], (*R)[7], (*R)[8], (*T)[2]};
  return PoseFrom3x4(m, path, 0);
}

Status WriteTumPoses(const std::string& path, const std::vector<StampedPose>& poses) {
  std::string text = "# timestamp tx ty tz qx qy qz qw\n";
  char buf[320];
  for (const auto& p : poses) {
    const Eigen::Quaterniond q(p.T.linear());
    const auto& t = p.T.translation();
    const int64_t sec = p.t_ns >= 0 ? p.t_ns / 1000000000 : -((-p.t_ns + 999999999) / 1000000000);
    const int64_t frac = p.t_ns - sec * 1000000000;
    std::snprintf(buf, sizeof(buf), "%lld.%09lld %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n",
                  static_cast<long long>(sec), static_cast<long long>(frac), t.x(), t.y(), t.z(), q.x(), q.y(), q.z(),
                  q.w());
    text += buf;
  }
  return internal::WriteFileAtomic(path, text, false);
}

}  // namespace hdmap::tools
