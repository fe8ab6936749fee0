/// @file inject.hpp
/// @brief Ray-consistent changes injected into real scans (map frame): an axis-aligned box put
/// into a scene occludes what the sensor saw behind it. Put a box into a later drive's scans
/// and it is an *added* object; put it into the scans a base map is built from (and not into
/// the drive's) and it is a *removed* one, through whose place the drive's rays now pass. Both
/// keep every ray of the scan consistent with one scene, unlike points pasted in or cut out.
/// Only rays that returned from behind the box sample it: a ray without a return (sky, beyond
/// range) stays without one, so faces seen only against the sky stay unsampled (little of a
/// box on the ground below the sensor's height).
///
/// For tests and benchmarks on real data (tests/workers/real_drive_test.cpp). Deterministic,
/// not thread-safe on one point vector.
#pragma once

#include <string>
#include <vector>

#include "hdmap/core/geometry/pose.hpp"

namespace hdmap::tools::sim {

struct InjectedBox {
  std::string name;
  core::Vec3 lo = core::Vec3::Zero(), hi = core::Vec3::Zero();  ///< map frame (m), lo < hi
};

/// The distance along the ray from `origin` in unit direction `dir` at which it enters `box`
/// (0 when the origin is inside it), or a negative value when it misses.
double RayEntersBox(const core::Vec3& origin, const core::Vec3& dir, const InjectedBox& box);

/// Moves every point whose ray from `origin` enters `box` before reaching the point to where it
/// enters (onto the box's surface). Returns the number of points moved.
size_t OccludeWithBox(const core::Vec3& origin, const InjectedBox& box, std::vector<core::Vec3>* points);

}  // namespace hdmap::tools::sim
