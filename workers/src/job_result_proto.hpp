// The job result as the job queue stores it (hdmap.v1.JobResult bytes): the one conversion from
// the domain JobResult, made by the worker when it finishes a job.
#pragma once

#include "hdmap/v1/jobs.pb.h"
#include "hdmap/workers/pipeline.hpp"

namespace hdmap::workers {

hdmap::v1::JobResult ToProto(const JobResult& r);

}  // namespace hdmap::workers
