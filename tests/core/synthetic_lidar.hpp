// A small analytic LiDAR for the dynamic-removal and change-detection tests (hdmap::testing):
// scenes of a ground plane, axis-aligned boxes (walls, cars, parcels) and vertical cylinders
// (poles), each primitive optionally moving at constant velocity; scans are exact ray casts with
// Gaussian range noise, returned in the map frame with the primitive that produced each point.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"

namespace hdmap::testing {

using core::Points;
using core::Vec3;

struct Box {
  Vec3 lo, hi;                   ///< at time 0 (map frame, m)
  Vec3 velocity = Vec3::Zero();  ///< m/s
  bool dynamic = false;          ///< truth label of its points
  std::string name;
};

struct Cylinder {
  double x = 0, y = 0, radius = 0.15, z0 = 0, z1 = 4;
  bool dynamic = false;
  std::string name;
};

/// A vertical rectangle (a sign board, a panel) of `width` × `height` centred at `centre`
/// (its bottom edge at centre.z - height / 2), turned by `yaw` about z (yaw 0: its normal is y).
struct Panel {
  Vec3 centre = Vec3::Zero();
  double yaw = 0, width = 2, height = 1.5;
  std::string name;
};

struct Scene {
  double ground_z = 0.0;
  bool has_ground = true;
  std::vector<Box> boxes;
  std::vector<Cylinder> cylinders;
  std::vector<Panel> panels;
};

/// Sensor: beams evenly spread in elevation, fixed azimuth step, one revolution per scan (no skew).
struct LidarModel {
  int beams = 32;
  double min_elevation_deg = -24.0;
  double max_elevation_deg = 12.0;
  double azimuth_step_deg = 0.4;
  double max_range_m = 60.0;
  double range_noise_m = 0.02;  ///< σ (m)
};

/// One labelled scan (map frame).
struct Scan {
  Vec3 origin = Vec3::Zero();
  Points points;
  std::vector<int> label;  ///< -1 ground, 0.. boxes, 1000.. cylinders, 2000.. panels
  std::vector<uint8_t> dynamic;
};

inline bool RayBox(const Vec3& o, const Vec3& d, const Vec3& lo, const Vec3& hi, double* t_hit) {
  double t0 = 0.0, t1 = std::numeric_limits<double>::infinity();
  for (int i = 0; i < 3; ++i) {
    if (std::abs(d[i]) < 1e-12) {
      if (o[i] < lo[i] || o[i] > hi[i]) return false;
      continue;
    }
    double a = (lo[i] - o[i]) / d[i], b = (hi[i] - o[i]) / d[i];
    if (a > b) std::swap(a, b);
    t0 = std::max(t0, a);
    t1 = std::min(t1, b);
    if (t0 > t1) return false;
  }
  if (t0 <= 1e-9) return false;  // sensor inside the box: ignore
  *t_hit = t0;
  return true;
}

inline bool RayCylinder(const Vec3& o, const Vec3& d, const Cylinder& c, double* t_hit) {
  const double ox = o.x() - c.x, oy = o.y() - c.y;
  const double a = d.x() * d.x() + d.y() * d.y();
  if (a < 1e-12) return false;
  const double b = 2 * (ox * d.x() + oy * d.y()), cc = ox * ox + oy * oy - c.radius * c.radius;
  const double disc = b * b - 4 * a * cc;
  if (disc < 0) return false;
  const double t = (-b - std::sqrt(disc)) / (2 * a);
  if (t <= 1e-9) return false;
  const double z = o.z() + t * d.z();
  if (z < c.z0 || z > c.z1) return false;
  *t_hit = t;
  return true;
}

inline bool RayPanel(const Vec3& o, const Vec3& d, const Panel& p, double* t_hit) {
  const Vec3 n(-std::sin(p.yaw), std::cos(p.yaw), 0.0), along(std::cos(p.yaw), std::sin(p.yaw), 0.0);
  const double dn = d.dot(n);
  if (std::abs(dn) < 1e-12) return false;
  const double t = (p.centre - o).dot(n) / dn;
  if (t <= 1e-9) return false;
  const Vec3 q = o + d * t - p.centre;
  if (std::abs(q.dot(along)) > p.width / 2 || std::abs(q.z()) > p.height / 2) return false;
  *t_hit = t;
  return true;
}

/// Casts one scan of `scene` at time `t` (s) from `origin`.
inline Scan CastScan(const Scene& scene, const LidarModel& lidar, const Vec3& origin, double t, std::mt19937& rng) {
  Scan scan;
  scan.origin = origin;
  std::normal_distribution<double> noise(0.0, lidar.range_noise_m);
  // Only primitives within range can be hit.
  auto near = [&](const Vec3& lo, const Vec3& hi) {
    return (origin.cwiseMax(lo).cwiseMin(hi) - origin).norm() <= lidar.max_range_m;
  };
  std::vector<std::pair<Vec3, Vec3>> boxes;
  std::vector<size_t> box_index;
  for (size_t k = 0; k < scene.boxes.size(); ++k) {
    const Box& b = scene.boxes[k];
    const Vec3 lo = b.lo + b.velocity * t, hi = b.hi + b.velocity * t;
    if (!near(lo, hi)) continue;
    boxes.emplace_back(lo, hi);
    box_index.push_back(k);
  }
  std::vector<size_t> cyl_index;
  for (size_t k = 0; k < scene.cylinders.size(); ++k) {
    const Cylinder& c = scene.cylinders[k];
    if (near(Vec3(c.x - c.radius, c.y - c.radius, c.z0), Vec3(c.x + c.radius, c.y + c.radius, c.z1))) {
      cyl_index.push_back(k);
    }
  }
  const int n_az = static_cast<int>(std::round(360.0 / lidar.azimuth_step_deg));
  for (int bi = 0; bi < lidar.beams; ++bi) {
    const double el = (lidar.min_elevation_deg +
                       (lidar.max_elevation_deg - lidar.min_elevation_deg) * bi / std::max(1, lidar.beams - 1)) *
                      M_PI / 180.0;
    for (int ai = 0; ai < n_az; ++ai) {
      const double az = ai * lidar.azimuth_step_deg * M_PI / 180.0;
      const Vec3 d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      double best = lidar.max_range_m;
      int label = -2;
      bool dyn = false;
      if (scene.has_ground && d.z() < -1e-9) {
        const double tg = (scene.ground_z - origin.z()) / d.z();
        if (tg > 0 && tg < best) best = tg, label = -1, dyn = false;
      }
      for (size_t j = 0; j < boxes.size(); ++j) {
        double th;
        if (RayBox(origin, d, boxes[j].first, boxes[j].second, &th) && th < best) {
          best = th, label = static_cast<int>(box_index[j]), dyn = scene.boxes[box_index[j]].dynamic;
        }
      }
      for (size_t k : cyl_index) {
        double th;
        if (RayCylinder(origin, d, scene.cylinders[k], &th) && th < best) {
          best = th, label = 1000 + static_cast<int>(k), dyn = scene.cylinders[k].dynamic;
        }
      }
      for (size_t k = 0; k < scene.panels.size(); ++k) {
        double th;
        if (RayPanel(origin, d, scene.panels[k], &th) && th < best)
          best = th, label = 2000 + static_cast<int>(k), dyn = false;
      }
      if (label == -2) continue;  // no return
      const double r = best + noise(rng);
      scan.points.push_back(origin + d * r);
      scan.label.push_back(label);
      scan.dynamic.push_back(dyn ? 1 : 0);
    }
  }
  return scan;
}

/// A straight drive: `frames` scans at `rate_hz`, sensor from `start` to `end` (height included).
inline std::vector<Scan> Drive(const Scene& scene, const LidarModel& lidar, const Vec3& start, const Vec3& end,
                               int frames, double rate_hz, unsigned seed, double t0 = 0.0) {
  std::mt19937 rng(seed);
  std::vector<Scan> scans;
  for (int f = 0; f < frames; ++f) {
    const double a = frames > 1 ? static_cast<double>(f) / (frames - 1) : 0.0;
    scans.push_back(CastScan(scene, lidar, start + (end - start) * a, t0 + f / rate_hz, rng));
  }
  return scans;
}

/// A street: ground, two facades (y = ±half_width) with a gap pattern, and poles along the kerbs.
inline Scene StreetBlock(double half_width = 9.0, double length = 120.0) {
  Scene s;
  const double x0 = -length / 2, x1 = length / 2;
  for (double x = x0; x < x1; x += 15.0) {  // facade segments 13 m long with 2 m gaps
    s.boxes.push_back({Vec3(x, half_width, 0), Vec3(x + 13, half_width + 0.6, 9), Vec3::Zero(), false, "facade_n"});
    s.boxes.push_back(
        {Vec3(x + 3, -half_width - 0.6, 0), Vec3(x + 16, -half_width, 7), Vec3::Zero(), false, "facade_s"});
  }
  for (double x = x0 + 5; x < x1; x += 12.0) {
    s.cylinders.push_back({x, half_width - 1.5, 0.15, 0.0, 5.0, false, "pole_n"});
    s.cylinders.push_back({x + 6, -half_width + 1.5, 0.12, 0.0, 4.0, false, "pole_s"});
  }
  return s;
}

}  // namespace hdmap::testing
