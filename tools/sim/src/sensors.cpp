// LiDAR geometry and the GNSS / attitude error processes (sensors.hpp).
#include "hdmap/tools/sim/sensors.hpp"

#include <algorithm>
#include <cmath>

namespace hdmap::tools::sim {
namespace {
constexpr double kDeg = M_PI / 180.0;
constexpr uint64_t kGnssStream = 0x6A55, kAttitudeStream = 0xA771;

// One Gauss-Markov step per axis with stationary stds `sigma`.
void GaussMarkov(Vec3* b, const Vec3& sigma, double dt, double tau, bool first, Rng& rng) {
  if (first) {
    for (int i = 0; i < 3; ++i) (*b)[i] = sigma[i] * rng.Normal();
    return;
  }
  const double phi = std::exp(-std::max(0.0, dt) / tau);
  const double q = std::sqrt(std::max(0.0, 1.0 - phi * phi));
  for (int i = 0; i < 3; ++i) (*b)[i] = phi * (*b)[i] + q * sigma[i] * rng.Normal();
}
}  // namespace

LidarGeometry MakeLidarGeometry(const LidarConfig& c) {
  LidarGeometry g;
  double lo = c.vfov_min_deg, hi = c.vfov_max_deg;
  if (std::isnan(lo) || std::isnan(hi)) {
    switch (c.beams) {
      case 16:
        lo = -15.0, hi = 15.0;
        break;
      case 32:
        lo = -25.0, hi = 15.0;
        break;
      case 128:
        lo = -25.0, hi = 15.0;
        break;
      default:
        lo = -24.8, hi = 2.0;
        break;
    }
    if (!std::isnan(c.vfov_min_deg)) lo = c.vfov_min_deg;
    if (!std::isnan(c.vfov_max_deg)) hi = c.vfov_max_deg;
  }
  g.vfov_min = lo * kDeg;
  g.vfov_max = hi * kDeg;
  for (int b = 0; b < c.beams; ++b) {
    const double e = c.beams == 1 ? g.vfov_min : g.vfov_min + (g.vfov_max - g.vfov_min) * b / (c.beams - 1);
    g.elevation.push_back(e);
    g.cos_el.push_back(std::cos(e));
    g.sin_el.push_back(std::sin(e));
  }
  g.columns = static_cast<int>(std::lround(360.0 / c.azimuth_resolution_deg));
  for (int k = 0; k < g.columns; ++k) {
    const double a = M_PI - 2.0 * M_PI * k / g.columns;
    g.azimuth.push_back(a);
    g.cos_az.push_back(std::cos(a));
    g.sin_az.push_back(std::sin(a));
  }
  g.T_vehicle_sensor = core::PoseFromXyzRpy(c.mount_x, c.mount_y, c.mount_z, c.mount_roll, c.mount_pitch, c.mount_yaw);
  return g;
}

GnssErrorModel::GnssErrorModel(const GnssConfig& config, uint64_t seed) : config_(config), rng_(seed, kGnssStream) {}

Vec3 GnssErrorModel::Next(double dt, Vec3* bias) {
  const Vec3 sb(config_.bias_horizontal_sigma_m, config_.bias_horizontal_sigma_m, config_.bias_vertical_sigma_m);
  GaussMarkov(&bias_, sb, dt, config_.bias_time_constant_s, first_, rng_);
  first_ = false;
  const Vec3 w(config_.horizontal_sigma_m * rng_.Normal(), config_.horizontal_sigma_m * rng_.Normal(),
               config_.vertical_sigma_m * rng_.Normal());
  if (bias) *bias = bias_;
  return w + bias_;
}

Vec3 GnssErrorModel::Variance() const {
  const double h = config_.horizontal_sigma_m * config_.horizontal_sigma_m +
                   config_.bias_horizontal_sigma_m * config_.bias_horizontal_sigma_m;
  const double v = config_.vertical_sigma_m * config_.vertical_sigma_m +
                   config_.bias_vertical_sigma_m * config_.bias_vertical_sigma_m;
  return {h, h, v};
}

AttitudeErrorModel::AttitudeErrorModel(const AttitudeConfig& config, uint64_t seed)
    : config_(config), rng_(seed, kAttitudeStream) {}

Vec3 AttitudeErrorModel::Next(double dt) {
  const double sb = config_.bias_sigma_deg * kDeg;
  GaussMarkov(&bias_, Vec3(sb, sb, sb), dt, config_.bias_time_constant_s, first_, rng_);
  first_ = false;
  const Vec3 w(config_.roll_sigma_deg * kDeg * rng_.Normal(), config_.pitch_sigma_deg * kDeg * rng_.Normal(),
               config_.yaw_sigma_deg * kDeg * rng_.Normal());
  return w + bias_;
}

Vec3 AttitudeErrorModel::Variance() const {
  const double b = std::pow(config_.bias_sigma_deg * kDeg, 2);
  return {std::pow(config_.roll_sigma_deg * kDeg, 2) + b, std::pow(config_.pitch_sigma_deg * kDeg, 2) + b,
          std::pow(config_.yaw_sigma_deg * kDeg, 2) + b};
}

Vec3 RpyFromRotation(const core::Mat3& R) {
  const double pitch = -std::asin(std::clamp(R(2, 0), -1.0, 1.0));
  const double roll = std::atan2(R(2, 1), R(2, 2));
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  return {roll, pitch, yaw};
}

}  // namespace hdmap::tools::sim
