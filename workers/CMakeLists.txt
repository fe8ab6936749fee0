# workers/: the jobs a worker runs (drive logs through the stages register -> dynamic -> change ->
# publish; review apply; revert) and the job loop. hdmap_workers may link storage, codec and core
# only (docs/architecture.md).
hdmap_add_library(hdmap_workers
  SOURCES
    src/pipeline.cpp
    src/pipeline_settings.cpp
    src/stages/log_frames.cpp
    src/stages/register_stage.cpp
    src/stages/dynamic_stage.cpp
    src/stages/change_stage.cpp
    src/stages/publish_stage.cpp
    src/stages/commit.cpp
    src/review_apply.cpp
    src/revert.cpp
    src/truth_scorer.cpp
    src/job_result_proto.cpp
    src/map_snapshot.cpp
    src/region_payload.cpp
    src/worker.cpp
  PUBLIC_DEPS hdmap::core hdmap::geo hdmap::storage hdmap::logio
  PRIVATE_DEPS hdmap::proto hdmap::codec hdmap::projector_yaml TBB::tbb)

# hdmap-worker: the job loop as a process of its own (docs/workers.md, "Worker processes"). It
# reads hdmapd's config format, so it links the server's config loader (not the gRPC service).
hdmap_add_executable(hdmap-worker SOURCES hdmap-worker/main.cpp
  DEPS hdmap::workers hdmap::server hdmap::storage CLI11::CLI11 spdlog::spdlog)
