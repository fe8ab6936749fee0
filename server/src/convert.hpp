// Conversions between the storage domain types (hdmap/storage/stores.hpp) and the hdmap.v1 API
// messages. Pure functions; no validation (validation.hpp does that before anything converts).
#pragma once

#include "hdmap/storage/stores.hpp"
#include "hdmap/v1/changes.pb.h"
#include "hdmap/v1/jobs.pb.h"
#include "hdmap/v1/maps.pb.h"
#include "hdmap/v1/tiles.pb.h"
#include "hdmap/v1/uploads.pb.h"

namespace hdmap::server {

hdmap::v1::TileKey ToProto(core::TileKey k);
core::TileKey FromProto(const hdmap::v1::TileKey& k);

hdmap::v1::TileLayout ToProto(const core::TileConfig& c);
hdmap::v1::ReviewPolicy ToProto(storage::ReviewPolicy p);
/// MapInfo without its projection (the caller parses projector_yaml).
hdmap::v1::MapInfo ToProtoNoProjection(const storage::MapInfo& m);

hdmap::v1::TileInfo ToProto(const storage::TileVersionInfo& t);
hdmap::v1::UploadState ToProto(storage::UploadState s);
hdmap::v1::UploadInfo ToProto(const storage::UploadInfo& u);

hdmap::v1::JobState ToProto(storage::JobState s);
hdmap::v1::JobKind ToProto(storage::JobKind k);
std::optional<storage::JobState> FromProto(hdmap::v1::JobState s);
/// Job without its result (ParseJobResult adds it).
hdmap::v1::Job ToProtoNoResult(const storage::Job& j);
/// Parses storage's Job.result bytes (hdmap.v1.JobResult). Errors: DATA_LOSS.
Status ParseJobResult(const storage::Job& j, hdmap::v1::Job* out);

hdmap::v1::ChangeType ToProto(storage::ChangeType t);
hdmap::v1::RegionState ToProto(storage::RegionState s);
hdmap::v1::ReviewState ToProto(storage::ReviewState s);
std::optional<storage::ChangeType> FromProto(hdmap::v1::ChangeType t);
std::optional<storage::RegionState> FromProto(hdmap::v1::RegionState s);
std::optional<storage::ReviewState> FromProto(hdmap::v1::ReviewState s);
hdmap::v1::ChangeRegion ToProto(const storage::ChangeRegion& r);
/// The region's evidence from its stored payload (workers' RegionPayload; a region stored without
/// one has no logs or cells). Errors: DATA_LOSS (a damaged payload).
Result<hdmap::v1::RegionEvidence> EvidenceToProto(const storage::ChangeRegion& r, double cell_size_m, bool held_tiles);
hdmap::v1::ChangeReport ToProto(const storage::ChangeReport& r);

}  // namespace hdmap::server
