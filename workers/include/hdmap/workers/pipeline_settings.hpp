/// @file pipeline_settings.hpp
/// @brief Every setting of the drive-log pipeline (PipelineConfig) by the name the YAML configs
/// use (`pipeline:` in hdmapd's `workers` section), with its unit, range and meaning: the one
/// table the config loader reads keys through, the docs list (docs/workers.md, "Settings") and
/// `hdmapd --describe-pipeline` prints. Keys are `<section>.<name>`, sections registration, ndt,
/// dynamic, change, cluster, ledger and the top-level ones; names carry their unit (`_m`, `_deg`,
/// `_s`) where they have one. Ranges are inclusive; PipelineConfig::Validate checks the
/// cross-field rules after a load.
#pragma once

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "hdmap/workers/pipeline.hpp"

namespace hdmap::workers {

struct PipelineSetting {
  std::string key;  ///< "registration.max_correction_m"
  std::variant<double*, int*, uint32_t*, uint64_t*, bool*> field;
  double min = 0, max = 0;  ///< inclusive (bool: unused)
  std::string doc;          ///< one line: meaning and unit
  /// The current value as text (the default, on a default-constructed config).
  std::string ValueText() const;
  /// Sets the field from a number (bool: 0/1). Errors: INVALID_ARGUMENT saying what is wrong
  /// (out of range, non-finite, non-integer for an integer field); the caller names the key.
  Status Set(double value) const;
};

/// The table over `config`'s fields (pointers into it: keep `config` alive while using them).
/// Not listed: num_threads (workers.pipeline_threads), tile_cache_bytes (workers.tile_cache_bytes),
/// and the resolutions the map's tile layout fixes (dynamic/change resolution, change ndt_layer).
std::vector<PipelineSetting> PipelineSettings(PipelineConfig* config);

/// Sets one setting from "key=value" text (a number, or true/false), as `hdmapctl pipeline run
/// --set` and `hdmap-bench pipeline --set` take it, then validates the config. Errors:
/// INVALID_ARGUMENT naming the key (unknown, not a number, out of range, invalid config).
Status SetPipelineSetting(const std::string& key_eq_value, PipelineConfig* config);

/// "key | default | range | meaning" rows, one per setting, for docs and --describe-pipeline.
std::string DescribePipelineSettings();

}  // namespace hdmap::workers
