// Semantic checks of drive-log messages (log_validation.hpp).
#include "hdmap/storage/log/log_validation.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <set>
#include <string>

#include "hdmap/storage/log/lidar_points.hpp"

namespace hdmap::storage {
namespace {

using hdmap::v1::DriveLogFrame;
using hdmap::v1::DriveLogHeader;

std::string Num(double v) {
  char b[32];
  std::snprintf(b, sizeof(b), "%.9g", v);
  return b;
}

Status Bad(std::string_view field, const std::string& what) {
  return Status::InvalidArgument(std::string(field) + " " + what);
}

Status CheckFiniteIn(double v, double lo, double hi, std::string_view field, std::string_view unit) {
  if (!std::isfinite(v)) return Bad(field, "is " + Num(v) + " (must be finite)");
  if (v < lo || v > hi) {
    return Bad(field, "is " + Num(v) + " " + std::string(unit) + ", outside [" + Num(lo) + ", " + Num(hi) + "]");
  }
  return Status::Ok();
}

Status CheckTimestamp(int64_t t, std::string_view field, const FrameLimits& l) {
  if (t < l.min_timestamp_ns || t > l.max_timestamp_ns) {
    return Bad(field, "is " + std::to_string(t) + " ns, outside [" + std::to_string(l.min_timestamp_ns) + ", " +
                          std::to_string(l.max_timestamp_ns) + "] (ns since the Unix epoch, UTC)");
  }
  return Status::Ok();
}

Status CheckId(const std::string& id, std::string_view field, bool required, const FrameLimits& l) {
  if (required && id.empty()) return Bad(field, "is empty");
  if (id.size() > l.max_id_bytes) {
    return Bad(field, "has " + std::to_string(id.size()) + " bytes (max " + std::to_string(l.max_id_bytes) + ")");
  }
  return Status::Ok();
}

// A 3x3 row-major covariance: empty, or 9 finite entries, symmetric, with a non-negative diagonal.
Status CheckCovariance(const google::protobuf::RepeatedField<double>& c, std::string_view field, const FrameLimits& l) {
  if (c.empty()) return Status::Ok();
  if (c.size() != 9) return Bad(field, "has " + std::to_string(c.size()) + " entries (must be 0 or 9, 3x3 row-major)");
  for (int i = 0; i < 9; ++i) {
    if (!std::isfinite(c[i]) || std::abs(c[i]) > l.max_covariance) {
      return Bad(field, "entry " + std::to_string(i) + " is " + Num(c[i]));
    }
  }
  for (int i = 0; i < 3; ++i) {
    if (c[i * 4] < 0) return Bad(field, "diagonal entry " + std::to_string(i) + " is negative (" + Num(c[i * 4]) + ")");
    for (int j = i + 1; j < 3; ++j) {
      const double a = c[i * 3 + j], b = c[j * 3 + i];
      if (std::abs(a - b) > 1e-9 * std::max({1.0, std::abs(a), std::abs(b)})) {
        return Bad(field, "is not symmetric (" + Num(a) + " vs " + Num(b) + ")");
      }
    }
  }
  return Status::Ok();
}

}  // namespace

Status ValidateTransform(const hdmap::v1::Transform& t, std::string_view name, bool optional, const FrameLimits& l) {
  const auto& m = t.m();
  if (m.empty() && optional) return Status::Ok();
  if (m.size() != 16) return Bad(name, "has " + std::to_string(m.size()) + " values (must be 16, 4x4 row-major)");
  for (int i = 0; i < 16; ++i) {
    if (!std::isfinite(m[i])) return Bad(name, "value " + std::to_string(i) + " is " + Num(m[i]));
  }
  if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1) return Bad(name, "last row is not 0 0 0 1");
  auto r = [&m](int i, int j) { return m[i * 4 + j]; };
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double dot = 0;
      for (int k = 0; k < 3; ++k) dot += r(k, i) * r(k, j);
      if (std::abs(dot - (i == j ? 1.0 : 0.0)) > l.rotation_tolerance) return Bad(name, "rotation is not orthonormal");
    }
  }
  const double det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1)) -
                     r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0)) +
                     r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
  if (std::abs(det - 1.0) > l.rotation_tolerance)
    return Bad(name, "rotation has determinant " + Num(det) + " (must be +1)");
  const double tn = std::sqrt(r(0, 3) * r(0, 3) + r(1, 3) * r(1, 3) + r(2, 3) * r(2, 3));
  if (tn > l.max_translation_m)
    return Bad(name, "translation is " + Num(tn) + " m (max " + Num(l.max_translation_m) + ")");
  return Status::Ok();
}

Status ValidateHeader(const DriveLogHeader& h, const FrameLimits& l) {
  if (h.format_version() != 1) {
    return Bad("DriveLogHeader.format_version", "is " + std::to_string(h.format_version()) + " (this build knows 1)");
  }
  HDMAP_RETURN_IF_ERROR(CheckId(h.log_id(), "DriveLogHeader.log_id", true, l));
  HDMAP_RETURN_IF_ERROR(CheckId(h.vehicle_id(), "DriveLogHeader.vehicle_id", false, l));
  HDMAP_RETURN_IF_ERROR(CheckId(h.map_id(), "DriveLogHeader.map_id", false, l));
  HDMAP_RETURN_IF_ERROR(CheckId(h.local_frame(), "DriveLogHeader.local_frame", false, l));
  HDMAP_RETURN_IF_ERROR(CheckTimestamp(h.start_time_ns(), "DriveLogHeader.start_time_ns", l));
  if (h.sensors().empty()) return Bad("DriveLogHeader.sensors", "is empty");
  if (static_cast<size_t>(h.sensors_size()) > l.max_sensors) {
    return Bad("DriveLogHeader.sensors",
               "has " + std::to_string(h.sensors_size()) + " entries (max " + std::to_string(l.max_sensors) + ")");
  }
  std::set<std::string> ids;
  for (int i = 0; i < h.sensors_size(); ++i) {
    const auto& s = h.sensors(i);
    const std::string f = "DriveLogHeader.sensors[" + std::to_string(i) + "]";
    HDMAP_RETURN_IF_ERROR(CheckId(s.id(), f + ".id", true, l));
    if (!ids.insert(s.id()).second) return Bad(f + ".id", "'" + s.id() + "' is not unique");
    HDMAP_RETURN_IF_ERROR(ValidateTransform(s.t_vehicle_sensor(), f + ".T_vehicle_sensor", false, l));
    if (!std::isfinite(s.rate_hz()) || s.rate_hz() < 0 || s.rate_hz() > 1e4) {
      return Bad(f + ".rate_hz", "is " + Num(s.rate_hz()) + " (must be in [0, 1e4], 0 if unknown)");
    }
  }
  HDMAP_RETURN_IF_ERROR(ValidateTransform(h.t_vehicle_gnss(), "DriveLogHeader.T_vehicle_gnss", true, l));
  HDMAP_RETURN_IF_ERROR(ValidateTransform(h.t_map_local(), "DriveLogHeader.T_map_local", true, l));
  if (std::abs(h.lidar_gnss_time_offset_ns()) > l.max_lidar_gnss_time_offset_ns) {
    return Bad("DriveLogHeader.lidar_gnss_time_offset_ns", "is " + std::to_string(h.lidar_gnss_time_offset_ns()) +
                                                               " ns (max magnitude " +
                                                               std::to_string(l.max_lidar_gnss_time_offset_ns) + ")");
  }
  return Status::Ok();
}

Status ValidateFrame(const DriveLogFrame& f, const FrameLimits& l) {
  HDMAP_RETURN_IF_ERROR(CheckId(f.sensor_id(), "DriveLogFrame.sensor_id", true, l));
  HDMAP_RETURN_IF_ERROR(CheckTimestamp(f.timestamp_ns(), "DriveLogFrame.timestamp_ns", l));
  if (f.has_gnss()) {
    const auto& g = f.gnss();
    HDMAP_RETURN_IF_ERROR(CheckFiniteIn(g.latitude_deg(), -90, 90, "DriveLogFrame.gnss.latitude_deg", "deg"));
    HDMAP_RETURN_IF_ERROR(CheckFiniteIn(g.longitude_deg(), -180, 180, "DriveLogFrame.gnss.longitude_deg", "deg"));
    HDMAP_RETURN_IF_ERROR(
        CheckFiniteIn(g.height_m(), l.min_height_m, l.max_height_m, "DriveLogFrame.gnss.height_m", "m"));
    HDMAP_RETURN_IF_ERROR(CheckCovariance(g.position_covariance(), "DriveLogFrame.gnss.position_covariance", l));
    if (!hdmap::v1::GnssFixType_IsValid(g.fix_type())) {
      return Bad("DriveLogFrame.gnss.fix_type", "is " + std::to_string(g.fix_type()) + " (not a GnssFixType)");
    }
  }
  if (f.has_ins()) {
    const auto& q = f.ins();
    const double c[4] = {q.qw(), q.qx(), q.qy(), q.qz()};
    for (double v : c) {
      if (!std::isfinite(v)) return Bad("DriveLogFrame.ins quaternion", "has a non-finite component (" + Num(v) + ")");
    }
    const double norm = std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + c[3] * c[3]);
    if (std::abs(norm - 1.0) > l.quaternion_norm_tolerance) {
      return Bad("DriveLogFrame.ins quaternion", "has norm " + Num(norm) + " (must be 1)");
    }
    HDMAP_RETURN_IF_ERROR(CheckCovariance(q.orientation_covariance(), "DriveLogFrame.ins.orientation_covariance", l));
  }
  if (f.has_odometry()) {
    HDMAP_RETURN_IF_ERROR(CheckFiniteIn(f.odometry().speed_mps(), -l.max_speed_mps, l.max_speed_mps,
                                        "DriveLogFrame.odometry.speed_mps", "m/s"));
    HDMAP_RETURN_IF_ERROR(CheckFiniteIn(f.odometry().yaw_rate_rps(), -l.max_yaw_rate_rps, l.max_yaw_rate_rps,
                                        "DriveLogFrame.odometry.yaw_rate_rps", "rad/s"));
  }
  HDMAP_RETURN_IF_ERROR(ValidateTransform(f.t_local_vehicle(), "DriveLogFrame.T_local_vehicle", true, l));

  // Points: sizes first (without allocating), then values.
  const auto& p = f.points();
  if (p.xyzi().size() / kBytesPerPoint > l.max_points) {
    return Bad("DriveLogFrame.points", "has " + std::to_string(p.xyzi().size() / kBytesPerPoint) + " points (max " +
                                           std::to_string(l.max_points) + ")");
  }
  auto count = LidarPointCount(p);
  if (!count.ok()) return Status::InvalidArgument(count.status().message());
  const size_t n = *count;
  if (n < l.min_points) {
    return Bad("DriveLogFrame.points",
               "has " + std::to_string(n) + " points (min " + std::to_string(l.min_points) + ")");
  }
  if (!l.check_point_values) return Status::Ok();
  const double max_r2 = l.max_point_range_m * l.max_point_range_m;
  const char* xyzi = p.xyzi().data();
  for (size_t i = 0; i < n; ++i) {
    float v[4];
    std::memcpy(v, xyzi + i * kBytesPerPoint, sizeof(v));
    // One finiteness test for all four values: NaN or Inf makes the sum non-finite.
    const double r2 = double(v[0]) * v[0] + double(v[1]) * v[1] + double(v[2]) * v[2];
    if (!std::isfinite(r2 + v[3])) {
      return Bad("DriveLogFrame.points", "point " + std::to_string(i) + " is not finite (" + Num(v[0]) + ", " +
                                             Num(v[1]) + ", " + Num(v[2]) + ", i=" + Num(v[3]) + ")");
    }
    if (r2 > max_r2) {
      return Bad("DriveLogFrame.points", "point " + std::to_string(i) + " is " + Num(std::sqrt(r2)) +
                                             " m from the sensor (max " + Num(l.max_point_range_m) + ")");
    }
  }
  if (!p.time_offsets().empty()) {
    const char* t = p.time_offsets().data();
    for (size_t i = 0; i < n; ++i) {
      float dt;
      std::memcpy(&dt, t + i * kBytesPerTimeOffset, sizeof(dt));
      if (!(dt >= 0.0f && dt <= l.max_time_offset_s)) {  // also rejects NaN
        return Bad("DriveLogFrame.points.time_offsets", "entry " + std::to_string(i) + " is " + Num(dt) +
                                                            " s (must be in [0, " + Num(l.max_time_offset_s) + "])");
      }
    }
  }
  return Status::Ok();
}

Status DriveLogValidator::CheckHeader(const DriveLogHeader& header) {
  if (end_seen_) return Status::InvalidArgument("a header after the end of the log");
  if (have_header_) return Status::InvalidArgument("a second header");
  HDMAP_RETURN_IF_ERROR(ValidateHeader(header, limits_));
  for (const auto& s : header.sensors()) last_timestamp_ns_.emplace(s.id(), INT64_MIN);
  have_header_ = true;
  return Status::Ok();
}

Status DriveLogValidator::CheckFrame(const DriveLogFrame& frame) {
  const std::string where = "frame " + std::to_string(next_index_) + ": ";
  if (!have_header_) return Status::InvalidArgument(where + "a frame before the header");
  if (end_seen_) return Status::InvalidArgument(where + "a frame after the end of the log");
  Status s = ValidateFrame(frame, limits_);
  if (!s.ok()) return s.WithContext(where.substr(0, where.size() - 2));
  if (frame.index() != next_index_) {
    return Status::InvalidArgument(where + "DriveLogFrame.index is " + std::to_string(frame.index()) + " (expected " +
                                   std::to_string(next_index_) + ")");
  }
  auto it = last_timestamp_ns_.find(frame.sensor_id());
  if (it == last_timestamp_ns_.end()) {
    return Status::InvalidArgument(where + "DriveLogFrame.sensor_id '" + frame.sensor_id() +
                                   "' is not declared in the header");
  }
  if (frame.timestamp_ns() < it->second) {
    return Status::InvalidArgument(where + "DriveLogFrame.timestamp_ns " + std::to_string(frame.timestamp_ns()) +
                                   " is before the previous frame of sensor '" + frame.sensor_id() + "' (" +
                                   std::to_string(it->second) + ")");
  }
  it->second = frame.timestamp_ns();
  ++next_index_;
  return Status::Ok();
}

Status DriveLogValidator::CheckEnd(uint64_t frame_count) {
  if (!have_header_) return Status::InvalidArgument("the end of the log before its header");
  if (end_seen_) return Status::InvalidArgument("a second end of the log");
  if (frame_count != next_index_) {
    return Status::InvalidArgument("the end of the log counts " + std::to_string(frame_count) +
                                   " frames, the log has " + std::to_string(next_index_));
  }
  end_seen_ = true;
  return Status::Ok();
}

namespace {
constexpr const char* kValidatorStateFormat = "hdmap-log-validator-1";
}  // namespace

std::string DriveLogValidator::SaveState() const {
  nlohmann::json j;
  j["format"] = kValidatorStateFormat;
  j["header_seen"] = have_header_;
  j["end_seen"] = end_seen_;
  j["frames"] = next_index_;
  nlohmann::json sensors = nlohmann::json::object();
  for (const auto& [id, t] : last_timestamp_ns_) sensors[id] = t;
  j["last_timestamp_ns"] = std::move(sensors);
  return j.dump();
}

Status DriveLogValidator::RestoreState(std::string_view saved) {
  DriveLogValidator v(limits_);
  try {
    const auto j = nlohmann::json::parse(saved);
    if (!j.is_object() || j.at("format").get<std::string>() != kValidatorStateFormat) {
      return Status::DataLoss("log validator state: unknown format");
    }
    v.have_header_ = j.at("header_seen").get<bool>();
    v.end_seen_ = j.at("end_seen").get<bool>();
    v.next_index_ = j.at("frames").get<uint64_t>();
    for (const auto& [id, t] : j.at("last_timestamp_ns").items()) v.last_timestamp_ns_[id] = t.get<int64_t>();
  } catch (const nlohmann::json::exception& e) {
    return Status::DataLoss(std::string("log validator state: ") + e.what());
  }
  if (v.end_seen_ && !v.have_header_) return Status::DataLoss("log validator state: an end without a header");
  *this = std::move(v);
  return Status::Ok();
}

}  // namespace hdmap::storage
