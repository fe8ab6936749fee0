#include "hdmap/workers/truth_scorer.hpp"

#include <sstream>

namespace hdmap::workers {

Status TruthLabelScorer::OnFrame(const ObservedFrame& f) {
  if (f.labels.empty()) return Status::Ok();
  const std::vector<uint8_t> dynamic = f.dynamic.DynamicMask(core::Transformed(f.pose, f.points));
  uint64_t ls = 0, ld = 0, sk = 0, dr = 0;
  for (size_t i = 0; i < f.labels.size() && i < f.points.size(); ++i) {
    if (f.labels[i] != 1 && f.labels[i] != 2) continue;
    const bool dyn = dynamic[i] != 0;
    if (f.labels[i] == 1) {
      ++ls;
      sk += !dyn;
    } else {
      ++ld;
      dr += dyn;
    }
  }
  labelled_static_ += ls, labelled_dynamic_ += ld, static_kept_ += sk, dynamic_removed_ += dr;
  return Status::Ok();
}

double TruthLabelScorer::sa() const {
  const uint64_t n = labelled_static();
  return n > 0 ? double(static_kept()) / double(n) : -1.0;
}

double TruthLabelScorer::da() const {
  const uint64_t n = labelled_dynamic();
  return n > 0 ? double(dynamic_removed()) / double(n) : -1.0;
}

std::string TruthLabelScorer::SummaryJson() const {
  std::ostringstream o;
  o << "\"labelled_static\":" << labelled_static() << ",\"labelled_dynamic\":" << labelled_dynamic()
    << ",\"dynamic_sa\":" << sa() << ",\"dynamic_da\":" << da();
  return o.str();
}

}  // namespace hdmap::workers
