// Simulator sensor noise: the GNSS and attitude errors have the configured statistics, measured
// on the error processes over long runs and on the values a simulated drive log carries.
#include <gtest/gtest.h>

#include <GeographicLib/LocalCartesian.hpp>
#include <cmath>
#include <vector>

#include "hdmap/tools/sim/simulator.hpp"

namespace hdmap::tools::sim {
namespace {

constexpr double kDeg = M_PI / 180.0;

struct Stats {
  double mean = 0, std = 0;
};
Stats Compute(const std::vector<double>& v) {
  Stats s;
  for (double x : v) s.mean += x;
  s.mean /= v.size();
  for (double x : v) s.std += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(s.std / (v.size() - 1));
  return s;
}
double Lag1(const std::vector<double>& v) {
  const Stats s = Compute(v);
  double c = 0;
  for (size_t i = 1; i < v.size(); ++i) c += (v[i] - s.mean) * (v[i - 1] - s.mean);
  return c / ((v.size() - 1) * s.std * s.std);
}

// With N samples the sample std of white noise has a relative std of 1/sqrt(2N): 0.22 % at 1e5.
TEST(GnssErrorModel, WhiteNoiseHasTheConfiguredSigma) {
  GnssConfig cfg;
  cfg.horizontal_sigma_m = 1.5;
  cfg.vertical_sigma_m = 2.5;
  cfg.bias_horizontal_sigma_m = cfg.bias_vertical_sigma_m = 0.0;
  GnssErrorModel m(cfg, 42);
  const int n = 100000;
  std::vector<double> e(n), nn(n), u(n);
  for (int i = 0; i < n; ++i) {
    const Vec3 v = m.Next(0.1);
    e[i] = v.x(), nn[i] = v.y(), u[i] = v.z();
  }
  for (const auto& [v, sigma] : {std::pair{&e, 1.5}, {&nn, 1.5}, {&u, 2.5}}) {
    const Stats s = Compute(*v);
    EXPECT_NEAR(s.std / sigma, 1.0, 0.01);
    EXPECT_NEAR(s.mean, 0.0, 4.0 * sigma / std::sqrt(n));
    EXPECT_NEAR(Lag1(*v), 0.0, 0.015);  // white
  }
  EXPECT_NEAR(m.Variance().x(), 2.25, 1e-12);
  EXPECT_NEAR(m.Variance().z(), 6.25, 1e-12);
}

TEST(GnssErrorModel, BiasIsAStationaryGaussMarkovProcess) {
  GnssConfig cfg;
  cfg.horizontal_sigma_m = cfg.vertical_sigma_m = 0.0;
  cfg.bias_horizontal_sigma_m = 0.8;
  cfg.bias_vertical_sigma_m = 1.2;
  cfg.bias_time_constant_s = 2.0;
  // 400000 samples at 10 Hz = 40000 s = 10000 time constants: about 5000 independent samples.
  double std_e = 0, std_u = 0, lag_e = 0;
  const int runs = 2, n = 200000;
  for (int r = 0; r < runs; ++r) {
    GnssErrorModel m(cfg, 100 + r);
    std::vector<double> e(n), u(n);
    for (int i = 0; i < n; ++i) {
      Vec3 bias;
      const Vec3 v = m.Next(0.1, &bias);
      ASSERT_NEAR((v - bias).norm(), 0.0, 1e-12);  // no white part configured
      e[i] = v.x(), u[i] = v.z();
    }
    std_e += Compute(e).std / runs, std_u += Compute(u).std / runs, lag_e += Lag1(e) / runs;
  }
  EXPECT_NEAR(std_e / 0.8, 1.0, 0.04);
  EXPECT_NEAR(std_u / 1.2, 1.0, 0.04);
  EXPECT_NEAR(lag_e, std::exp(-0.1 / 2.0), 0.005);  // slowly varying: phi = 0.951
}

TEST(AttitudeErrorModel, NoiseHasTheConfiguredSigma) {
  AttitudeConfig cfg;
  cfg.roll_sigma_deg = 0.1;
  cfg.pitch_sigma_deg = 0.2;
  cfg.yaw_sigma_deg = 0.5;
  AttitudeErrorModel m(cfg, 9);
  const int n = 100000;
  std::vector<double> r(n), p(n), y(n);
  for (int i = 0; i < n; ++i) {
    const Vec3 v = m.Next(0.1);
    r[i] = v.x(), p[i] = v.y(), y[i] = v.z();
  }
  EXPECT_NEAR(Compute(r).std / (0.1 * kDeg), 1.0, 0.01);
  EXPECT_NEAR(Compute(p).std / (0.2 * kDeg), 1.0, 0.01);
  EXPECT_NEAR(Compute(y).std / (0.5 * kDeg), 1.0, 0.01);
  EXPECT_NEAR(Compute(y).mean, 0.0, 4.0 * 0.5 * kDeg / std::sqrt(n));
}

// A long drive with a minimal LiDAR: the log's GNSS fixes and INS attitudes, converted back with
// GeographicLib, differ from the truth by exactly the recorded errors, and those errors have the
// configured statistics.
TEST(SimulatedLog, GnssAndAttitudeInTheLogHaveTheConfiguredStatistics) {
  SimConfig c;
  c.route.length_m = 3000;  // 300 s at 10 m/s: 3000 frames
  c.route.margin_m = 20;
  c.lidar.beams = 1;
  c.lidar.vfov_min_deg = c.lidar.vfov_max_deg = -10;
  c.lidar.azimuth_resolution_deg = 10;
  c.gnss.horizontal_sigma_m = 1.5;
  c.gnss.vertical_sigma_m = 2.5;
  c.gnss.bias_horizontal_sigma_m = c.gnss.bias_vertical_sigma_m = 0.0;
  c.attitude.roll_sigma_deg = 0.2;
  c.attitude.pitch_sigma_deg = 0.2;
  c.attitude.yaw_sigma_deg = 0.5;
  c.seed = 4;
  auto sim = Simulator::Create(c);
  ASSERT_TRUE(sim.ok()) << sim.status().ToString();
  GeographicLib::LocalCartesian lc(c.origin.latitude_deg, c.origin.longitude_deg, c.origin.height_m);
  std::vector<double> ge, gn, gu, ar, ap, ay;
  auto r = (*sim)->Run([](const v1::DriveLogHeader&) { return Status::Ok(); },
                       [&](const v1::DriveLogFrame& f, const FrameTruth& t) {
                         // GNSS: log value -> world -> ENU at the fix, minus the true antenna.
                         double x, y, z;
                         std::vector<double> M(9);
                         lc.Forward(f.gnss().latitude_deg(), f.gnss().longitude_deg(), f.gnss().height_m(), x, y, z, M);
                         // The error is drawn in the ENU frame at the true fix.
                         core::Mat3 R_true;
                         double la, lo, he;
                         (*sim)->ToGeodetic(t.gnss_antenna_world, &la, &lo, &he, &R_true);
                         const core::Mat3 R = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(M.data());
                         EXPECT_LT(core::RotationAngle(R, R_true), 3e-6);  // metres apart: ~1e-6 rad
                         const Vec3 err = R_true.transpose() * (Vec3(x, y, z) - t.gnss_antenna_world);
                         EXPECT_NEAR((err - t.gnss_error_enu).norm(), 0.0, 1e-6);
                         EXPECT_EQ(f.gnss().position_covariance_size(), 9);
                         EXPECT_NEAR(f.gnss().position_covariance(0), 2.25, 1e-12);
                         EXPECT_NEAR(f.gnss().position_covariance(8), 6.25, 1e-12);
                         ge.push_back(err.x()), gn.push_back(err.y()), gu.push_back(err.z());
                         // Attitude: reported R_enu_vehicle vs the truth, as roll/pitch/yaw differences.
                         const Eigen::Quaterniond q(f.ins().qw(), f.ins().qx(), f.ins().qy(), f.ins().qz());
                         EXPECT_NEAR(q.norm(), 1.0, 1e-9);
                         const Vec3 meas = RpyFromRotation(q.toRotationMatrix());
                         // The INS reports in the ENU frame at the true fix too.
                         const Vec3 truth = RpyFromRotation(R_true.transpose() * t.T_world_vehicle.linear());
                         Vec3 d = meas - truth;
                         for (int i = 0; i < 3; ++i) d[i] = std::remainder(d[i], 2 * M_PI);
                         EXPECT_NEAR((d - t.attitude_error_rpy).norm(), 0.0, 1e-9);
                         ar.push_back(d.x()), ap.push_back(d.y()), ay.push_back(d.z());
                         return Status::Ok();
                       });
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_GE(ge.size(), 2900u);
  // 3000 samples: relative std error of a std 1.3 %; allow 5 %.
  EXPECT_NEAR(Compute(ge).std / 1.5, 1.0, 0.05);
  EXPECT_NEAR(Compute(gn).std / 1.5, 1.0, 0.05);
  EXPECT_NEAR(Compute(gu).std / 2.5, 1.0, 0.05);
  EXPECT_NEAR(Compute(ge).mean, 0.0, 4 * 1.5 / std::sqrt(ge.size()));
  EXPECT_NEAR(Compute(ar).std / (0.2 * kDeg), 1.0, 0.05);
  EXPECT_NEAR(Compute(ap).std / (0.2 * kDeg), 1.0, 0.05);
  EXPECT_NEAR(Compute(ay).std / (0.5 * kDeg), 1.0, 0.05);
}

TEST(SimulatedLog, GnssBiasVariesSlowlyOverTheDrive) {
  // Default GNSS model: 1.5 m white noise plus a 0.8 m Gauss-Markov bias with tau = 120 s. The
  // recorded error minus its recorded bias is white with sigma 1.5 m; the bias steps by
  // sqrt(1 - phi^2) * 0.8 m = 3.3 cm (std) per 0.1 s fix, phi = exp(-0.1 / 120).
  SimConfig c;
  c.route.length_m = 1500;
  c.route.margin_m = 20;
  c.lidar.beams = 1;
  c.lidar.vfov_min_deg = c.lidar.vfov_max_deg = -10;
  c.lidar.azimuth_resolution_deg = 10;
  auto sim = Simulator::Create(c);
  ASSERT_TRUE(sim.ok());
  std::vector<double> white, steps;
  double prev = NAN;
  auto r = (*sim)->Run([](const v1::DriveLogHeader&) { return Status::Ok(); },
                       [&](const v1::DriveLogFrame&, const FrameTruth& t) {
                         white.push_back(t.gnss_error_enu.x() - t.gnss_bias_enu.x());
                         if (!std::isnan(prev)) steps.push_back(t.gnss_bias_enu.x() - prev);
                         prev = t.gnss_bias_enu.x();
                         return Status::Ok();
                       });
  ASSERT_TRUE(r.ok());
  ASSERT_GE(white.size(), 1400u);
  EXPECT_NEAR(Compute(white).std / 1.5, 1.0, 0.06);
  EXPECT_NEAR(Lag1(white), 0.0, 0.1);
  const double step_sigma = 0.8 * std::sqrt(1.0 - std::exp(-2.0 * 0.1 / 120.0));
  EXPECT_NEAR(Compute(steps).std / step_sigma, 1.0, 0.08);
}

}  // namespace
}  // namespace hdmap::tools::sim
