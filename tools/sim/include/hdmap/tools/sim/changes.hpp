/// @file changes.hpp
/// @brief The `changed` scenario: edits of the base world, and their ground truth.
///
/// Starting from the base city of the same seed, a separate random stream picks objects along the
/// driven part of the route (s in [margin, length - margin]) and:
/// - extends buildings (an annex into a side gap, overlapping the old facade by 0.25 m, or a
///   ground-floor extension in front when there is no gap): type `extended` (an added volume);
/// - removes buildings, street lights and signs: type `removed`;
/// - moves parked cars to a free parking slot 8-60 m away: type `moved` (a removed and an added volume);
/// - adds road-works barriers in a free stretch of a parking lane: type `added`.
/// Counts are per km of route (rounded, at least one of each kind whose rate is > 0 when the
/// route has a candidate). Object ids of untouched objects are the base ids; new objects get ids
/// after the base world's.
///
/// The voxel change mask (ComputeChangeMask) compares surface occupancy of the two worlds at the
/// evidence resolution; see mask.hpp.
#pragma once

#include <cstdint>
#include <string_view>
#include <vector>

#include "hdmap/tools/sim/city.hpp"

namespace hdmap::tools::sim {

enum class ChangeType : uint8_t { kAdded, kRemoved, kMoved, kExtended };
std::string_view ChangeTypeName(ChangeType type);

struct ChangeConfig {
  double buildings_extended_per_km = 2.0;
  double buildings_removed_per_km = 1.5;
  double poles_removed_per_km = 3.0;
  double signs_removed_per_km = 3.0;
  double cars_moved_per_km = 3.0;
  double barriers_added_per_km = 1.5;
  double route_margin_m = 15.0;  ///< changes only at s in [margin, length - margin]
};

/// One injected change (an object-level truth record).
struct ChangeRecord {
  uint32_t id = 0;  ///< change id: 0, 1, ... in generation order
  ChangeType type = ChangeType::kAdded;
  ObjectKind kind = ObjectKind::kBuilding;
  uint32_t base_object_id = kNoObject;     ///< the object in the base world (kNoObject for added)
  uint32_t changed_object_id = kNoObject;  ///< the new object (kNoObject for removed; the annex for extended)
  bool has_before = false, has_after = false;
  OrientedBox before;       ///< the geometry that disappeared (removed, moved)
  OrientedBox after;        ///< the geometry that appeared (added, moved, extended: the annex only)
  double volume_m3 = 0.0;   ///< above-ground solid volume that appeared or disappeared (moved: the object's)
  double s = 0.0, d = 0.0;  ///< route coordinates of the change
};

struct ChangedWorld {
  std::vector<WorldObject> objects;
  std::vector<ChangeRecord> changes;
};

/// Applies the edits to a copy of the base city's objects. Deterministic per (config, seed, city).
ChangedWorld GenerateChanges(const CityLayout& base, const ChangeConfig& config, const CityConfig& city_config,
                             const Route& route, const Ground& ground, uint64_t seed);

/// Above-ground solid volume of the union of primitives (m^3), by point counting on a grid fine
/// enough for about 1 % accuracy.
double SolidVolume(const std::vector<Primitive>& prims, const Ground& ground);

}  // namespace hdmap::tools::sim
