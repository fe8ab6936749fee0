/// @file truth_scorer.hpp
/// @brief Scores the dynamic filter against per-point truth labels (simulator logs: 1 static,
/// 2 dynamic; other values are not scored), at full resolution: SA = static points kept /
/// static, DA = dynamic points removed / dynamic. A FrameObserver: the benchmark and the demo
/// attach it (hdmapd's `workers.score_truth_labels`); the labels never influence the filter.
/// Thread-safe (counters are atomic); the figures do not depend on the frame order.
#pragma once

#include <atomic>

#include "hdmap/workers/pipeline.hpp"

namespace hdmap::workers {

class TruthLabelScorer : public FrameObserver {
 public:
  Status OnFrame(const ObservedFrame& f) override;
  /// "labelled_static":…,"labelled_dynamic":…,"dynamic_sa":…,"dynamic_da":… (−1: no labels).
  std::string SummaryJson() const override;

  uint64_t labelled_static() const { return labelled_static_.load(); }
  uint64_t labelled_dynamic() const { return labelled_dynamic_.load(); }
  uint64_t static_kept() const { return static_kept_.load(); }
  uint64_t dynamic_removed() const { return dynamic_removed_.load(); }
  double sa() const;  ///< −1 without labelled static points
  double da() const;  ///< −1 without labelled dynamic points

 private:
  std::atomic<uint64_t> labelled_static_{0}, labelled_dynamic_{0}, static_kept_{0}, dynamic_removed_{0};
};

}  // namespace hdmap::workers
