/// @file output.hpp
/// @brief Writing a simulated drive to a directory: the drive log (storage::LogWriter) and the
/// truth files documented in docs/formats.md, "Simulator truth".
///
/// Files (in `dir`):
///   log.hdlog                the drive log (header + frames; labels per point)
///   trajectory_vehicle.tum   true T_world_vehicle per frame (TUM: t x y z qx qy qz qw)
///   trajectory_sensor.tum    true T_world_sensor per frame at the frame timestamp
///   frames.csv               per-frame truth: counts, speed, GNSS/INS errors
///   world.json               frame/origin, seeds, parameters, object counts, summary
///   map_projector_info.yaml  the world frame for Autoware-style consumers (LocalCartesian origin)
///   changes.json             changed scenario: the change records with their mask statistics
///   change_mask.csv          changed scenario: one line per changed voxel
///   actors.csv               dynamic scenario: actor poses per frame (actors within LiDAR range)
/// Truth files are written under temporary names and renamed when the run succeeds; the log is
/// renamed into place by LogWriter::Close. Nothing holds more than one frame in memory.
#pragma once

#include <cstdio>
#include <memory>
#include <string>

#include "hdmap/tools/sim/simulator.hpp"

namespace hdmap::tools::sim {

struct OutputOptions {
  bool overwrite = false;  ///< replace existing files (else ALREADY_EXISTS if log.hdlog exists)
  bool sync = true;        ///< fsync the log (LogWriterConfig::sync)
};

/// Paths of what RunToDirectory wrote ("" if not written for this scenario).
struct OutputFiles {
  std::string log, trajectory_vehicle, trajectory_sensor, frames_csv, world_json, projector_yaml, changes_json,
      change_mask_csv, actors_csv;
};

/// Streams the per-frame truth files and writes the rest at Finish. Not thread-safe.
class TruthWriter {
 public:
  /// Opens the streamed files in `dir` (which must exist) under temporary names.
  static Result<std::unique_ptr<TruthWriter>> Open(const Simulator& sim, const std::string& dir);
  ~TruthWriter();
  Status AddFrame(const FrameTruth& truth);
  /// Writes world.json, map_projector_info.yaml and, per scenario, changes.json, change_mask.csv,
  /// then renames every file to its final name. `log_path`: recorded in world.json.
  Status Finish(const SimSummary& summary, const std::string& log_path, OutputFiles* files);

 private:
  TruthWriter(const Simulator& sim, std::string dir) : sim_(sim), dir_(std::move(dir)) {}
  Status OpenStream(const std::string& name, std::FILE** f);
  const Simulator& sim_;
  std::string dir_;
  std::FILE* tum_vehicle_ = nullptr;
  std::FILE* tum_sensor_ = nullptr;
  std::FILE* frames_ = nullptr;
  std::FILE* actors_ = nullptr;
  std::vector<std::string> temp_names_;  // final names of files written under name + ".tmp"
};

/// Runs `sim` into `dir` (created if missing): DIR/log.hdlog and the truth files.
/// ALREADY_EXISTS if DIR/log.hdlog exists and !options.overwrite; INTERNAL / RESOURCE_EXHAUSTED on
/// write errors (nothing is left under the final names then).
Result<SimSummary> RunToDirectory(const Simulator& sim, const std::string& dir, const OutputOptions& options,
                                  OutputFiles* files);

/// Simulates `config` into one drive-log file at `path` (no truth files), calling `on_frame`
/// (optional) with each frame's truth as it is written. Returns the run's summary; the
/// simulator's change records go to `changes` when given. For tests and benchmarks.
Result<SimSummary> SimulateToLog(const SimConfig& config, const std::string& path, const FrameSink& on_frame = {},
                                 std::vector<ChangeRecord>* changes = nullptr);

}  // namespace hdmap::tools::sim
