// Street centreline and the ego vehicle's analytic motion (route.hpp).
#include "hdmap/tools/sim/route.hpp"

#include <algorithm>
#include <cmath>

#include "hdmap/tools/sim/rng.hpp"

namespace hdmap::tools::sim {
namespace {
// Gauss-Legendre 3-point nodes and weights on [-1, 1].
constexpr double kGlX = 0.7745966692414834;
constexpr double kGlW0 = 8.0 / 9.0, kGlW1 = 5.0 / 9.0;
constexpr double kTableExtra = 200.0;  // the table reaches this far beyond the world on both sides
}  // namespace

Route::Route(const RouteConfig& config, uint64_t seed) : config_(config) {
  Rng rng(seed, 0x2007E);
  psi0_ = std::isnan(config.heading_rad) ? rng.Uniform(-M_PI, M_PI) : config.heading_rad;
  const double amp[3] = {0.30, 0.12, 0.05};
  const double wavelength[3] = {800.0, 330.0, 150.0};
  for (int k = 0; k < 3; ++k) {
    a_[k] = config.curviness * amp[k];
    w_[k] = 2.0 * M_PI / wavelength[k];
    phi_[k] = rng.Uniform(0, 2 * M_PI);
  }
  table_s0_ = s_begin() - kTableExtra;
  const double s1 = s_end() + kTableExtra;
  const int n = static_cast<int>(std::ceil((s1 - table_s0_) / table_step_)) + 1;
  table_.resize(n);
  table_[0] = Vec2::Zero();
  for (int i = 1; i < n; ++i) {
    const double sa = table_s0_ + (i - 1) * table_step_;
    table_[i] = table_[i - 1] + Integrate(sa, sa + table_step_);
  }
  // Shift so that s = 0 lies at the world origin.
  const Vec2 origin = Point(0.0);
  for (auto& p : table_) p -= origin;
  const Vec2 e(std::cos(psi0_), std::sin(psi0_));
  along_.resize(n);
  for (int i = 0; i < n; ++i) along_[i] = table_[i].dot(e);
}

double Route::Heading(double s) const {
  s = std::clamp(s, table_s0_, table_s0_ + (table_.size() - 1) * table_step_);
  double psi = psi0_;
  for (int k = 0; k < 3; ++k) psi += a_[k] * std::sin(w_[k] * s + phi_[k]);
  return psi;
}

double Route::Curvature(double s) const {
  if (s < table_s0_ || s > table_s0_ + (table_.size() - 1) * table_step_) return 0.0;
  double c = 0.0;
  for (int k = 0; k < 3; ++k) c += a_[k] * w_[k] * std::cos(w_[k] * s + phi_[k]);
  return c;
}

Vec2 Route::Integrate(double s0, double s1) const {
  const double m = 0.5 * (s0 + s1), h = 0.5 * (s1 - s0);
  Vec2 sum = Vec2::Zero();
  const double xs[3] = {m - h * kGlX, m, m + h * kGlX};
  const double ws[3] = {kGlW1, kGlW0, kGlW1};
  for (int i = 0; i < 3; ++i) {
    const double psi = Heading(xs[i]);
    sum += ws[i] * Vec2(std::cos(psi), std::sin(psi));
  }
  return h * sum;
}

Vec2 Route::Point(double s) const {
  const double s_last = table_s0_ + (table_.size() - 1) * table_step_;
  if (s <= table_s0_) {
    const double psi = Heading(table_s0_);
    return table_.front() + (s - table_s0_) * Vec2(std::cos(psi), std::sin(psi));
  }
  if (s >= s_last) {
    const double psi = Heading(s_last);
    return table_.back() + (s - s_last) * Vec2(std::cos(psi), std::sin(psi));
  }
  const size_t i = std::min(table_.size() - 2, static_cast<size_t>((s - table_s0_) / table_step_));
  const double si = table_s0_ + i * table_step_;
  if (s == si) return table_[i];
  return table_[i] + Integrate(si, s);
}

Vec2 Route::ToWorld(double s, double d) const {
  const double psi = Heading(s);
  return Point(s) + d * Vec2(-std::sin(psi), std::cos(psi));
}

void Route::Project(const Vec2& xy, double* s_out, double* d_out) const {
  const Vec2 e(std::cos(psi0_), std::sin(psi0_));
  const double u = xy.dot(e);
  const auto it = std::lower_bound(along_.begin(), along_.end(), u);
  const size_t i = static_cast<size_t>(std::clamp<std::ptrdiff_t>(it - along_.begin(), 0, along_.size() - 1));
  double s = table_s0_ + i * table_step_;
  for (int iter = 0; iter < 12; ++iter) {
    const double psi = Heading(s);
    const Vec2 t(std::cos(psi), std::sin(psi)), n(-std::sin(psi), std::cos(psi));
    const Vec2 r = xy - Point(s);
    const double d = r.dot(n);
    const double denom = std::max(0.2, 1.0 - Curvature(s) * d);
    const double ds = r.dot(t) / denom;
    s += ds;
    if (std::abs(ds) < 1e-9) break;
  }
  const double psi = Heading(s);
  *s_out = s;
  *d_out = (xy - Point(s)).dot(Vec2(-std::sin(psi), std::cos(psi)));
}

void Route::ProjectPolyline(const Vec2& xy, double* s_out, double* d_out, int hint, int* segment) const {
  const std::ptrdiff_t last = static_cast<std::ptrdiff_t>(table_.size()) - 2;
  std::ptrdiff_t i;
  if (hint >= 0) {
    i = std::min<std::ptrdiff_t>(hint, last);
  } else {
    const Vec2 e(std::cos(psi0_), std::sin(psi0_));
    const auto it = std::lower_bound(along_.begin(), along_.end(), xy.dot(e));
    i = std::clamp<std::ptrdiff_t>(it - along_.begin() - 1, 0, last);
  }
  // Walk along the polyline towards the foot point; stop when it lies on segment i, or when the
  // walk turns back (the point faces a vertex: outside of a bend).
  int dir = 0;
  for (int iter = 0; iter < 400; ++iter) {
    const Vec2 a0 = table_[i], ab0 = table_[i + 1] - a0;
    const double t0 = (xy - a0).dot(ab0) / ab0.squaredNorm();
    const int want = t0 < 0 && i > 0 ? -1 : (t0 > 1 && i < last ? 1 : 0);
    if (want == 0 || want == -dir) break;
    dir = want;
    i += want;
  }
  Vec2 a = table_[i], ab = table_[i + 1] - a;
  const double t = (xy - a).dot(ab) / ab.squaredNorm();
  // Where consecutive segments both contain the foot point (inside of a bend), take the nearer.
  std::ptrdiff_t best_i = i;
  double best_t = std::clamp(t, 0.0, 1.0), best_d2 = (xy - a - best_t * ab).squaredNorm();
  for (std::ptrdiff_t j : {i - 1, i + 1}) {
    if (j < 0 || j > last) continue;
    const Vec2 aj = table_[j], abj = table_[j + 1] - aj;
    const double tj = std::clamp((xy - aj).dot(abj) / abj.squaredNorm(), 0.0, 1.0);
    const double d2 = (xy - aj - tj * abj).squaredNorm();
    if (d2 < best_d2 || (d2 == best_d2 && j < best_i)) best_i = j, best_t = tj, best_d2 = d2;
  }
  a = table_[best_i];
  ab = table_[best_i + 1] - a;
  const Vec2 u = ab.normalized();
  const Vec2 r = xy - a;
  if (segment) *segment = static_cast<int>(best_i);
  *s_out = table_s0_ + (static_cast<double>(best_i) + best_t) * table_step_;
  *d_out = u.x() * r.y() - u.y() * r.x();
}

Trajectory::Trajectory(const Route* route, const Ground* ground, const DriveConfig& config)
    : route_(route), ground_(ground), config_(config), omega_(2.0 * M_PI / config.speed_period_s) {
  duration_ = TimeAt(route->length());
}

double Trajectory::ArcLength(double t) const {
  return config_.speed_mps * t + config_.speed_variation_mps / omega_ * (1.0 - std::cos(omega_ * t));
}

double Trajectory::Speed(double t) const {
  return config_.speed_mps + config_.speed_variation_mps * std::sin(omega_ * t);
}

double Trajectory::Acceleration(double t) const { return config_.speed_variation_mps * omega_ * std::cos(omega_ * t); }

double Trajectory::YawRate(double t) const { return route_->Curvature(ArcLength(t)) * Speed(t); }

double Trajectory::TimeAt(double s) const {
  double t = s / config_.speed_mps;
  for (int i = 0; i < 50; ++i) {
    const double dt = (ArcLength(t) - s) / Speed(t);  // speed > 0 (validated)
    t -= dt;
    if (std::abs(dt) < 1e-12) break;
  }
  return t;
}

core::Pose Trajectory::VehiclePose(double t) const {
  const double s = ArcLength(t);
  const double psi = route_->Heading(s);
  const double kappa = route_->Curvature(s);
  const double d = config_.lane_offset_m;
  const Vec2 xy = route_->ToWorld(s, d);
  const Vec3 n = ground_->Normal(xy.x(), xy.y());
  const Vec3 tangent(std::cos(psi), std::sin(psi), 0.0);
  const Vec3 x = (tangent - tangent.dot(n) * n).normalized();
  const Vec3 y = n.cross(x);
  core::Mat3 r0;
  r0.col(0) = x;
  r0.col(1) = y;
  r0.col(2) = n;
  const double v = Speed(t);
  const double a_long = Acceleration(t);
  const double a_lat = v * v * (1.0 - kappa * d) * kappa;
  const double pitch = -config_.pitch_per_accel * a_long;
  const double roll = config_.roll_per_accel * a_lat;
  core::Pose T = core::Pose::Identity();
  T.linear() = r0 * core::RotationFromRpy(roll, pitch, 0.0);
  T.translation() = Vec3(xy.x(), xy.y(), ground_->Height(xy.x(), xy.y()));
  return T;
}

}  // namespace hdmap::tools::sim
