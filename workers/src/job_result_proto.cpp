#include "job_result_proto.hpp"

namespace hdmap::workers {

hdmap::v1::JobResult ToProto(const JobResult& r) {
  hdmap::v1::JobResult p;
  for (const FrameOutcome& f : r.frames) {
    hdmap::v1::FrameQuality* q = p.add_frames();
    q->set_index(f.index);
    q->set_timestamp_ns(f.timestamp_ns);
    if (f.alignment) {
      const core::Alignment& a = *f.alignment;
      *q->mutable_t_map_vehicle() = storage::TransformFromPose(a.transform);
      q->set_nvtl(a.nvtl);
      q->set_transform_probability(a.transform_probability);
      for (int row = 0; row < 6; ++row)
        for (int col = 0; col < 6; ++col) q->add_covariance(a.covariance(row, col));
      q->set_degenerate(a.degenerate);
    }
    q->set_accepted(f.accepted);
    q->set_reject_reason(f.reject_reason);
  }
  const PipelineStats& st = r.stats;
  p.set_frames_total(st.frames_total);
  p.set_frames_accepted(st.frames_accepted);
  p.set_frames_rejected(st.frames_rejected);
  p.set_report_id(st.report_id);
  p.set_map_version(st.map_version);
  p.set_tiles_updated(static_cast<uint32_t>(st.tiles_updated));
  p.set_summary_json(st.ToJson());
  return p;
}

}  // namespace hdmap::workers
