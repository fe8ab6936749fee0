// The fuzz targets over the parsers of untrusted bytes (issue 23): each takes arbitrary bytes and
// must return without crashing, leaking or tripping a sanitizer; a broken invariant aborts. The
// same functions are libFuzzer entry points (-DHDMAP_FUZZ=ON, tools/fuzz.sh) and are replayed over
// their committed corpora (tests/fuzz/corpus/<name>/) by fuzz_replay_test in every build.
#pragma once

#include <cstddef>
#include <cstdint>

namespace hdmap::fuzz {

/// A drive-log file (raw, or as chunk records given valid CRCs: log_repack.hpp): the reader (file header, chunks,
/// CRCs), the validator on the header and on each frame (at most 64), and each valid frame's points as the workers read
/// them (FramePoints with the frame's motion: unpacking, range gate, deskew).
int DriveLogOneInput(const uint8_t* data, size_t size);

/// An upload stream: bytes after the first two are a drive log (as for DriveLogOneInput) fed to hdmapd's streaming
/// validator (server/src/log_stream_validator.hpp) in pieces whose sizes the first two bytes
/// seed; every accepted piece is committed, a rejected one rolled back, and at each chunk boundary
/// the checkpoint must restore into a fresh validator at the same offset.
int UploadStreamOneInput(const uint8_t* data, size_t size);

/// `map_projector_info.yaml` text: parsed; whatever parses must write back (ProjectorInfoToYaml)
/// to text that parses to the same settings.
int ProjectorYamlOneInput(const uint8_t* data, size_t size);

/// google.rpc.Status bytes as a client receives them from a server (hdmap/errordetails): whatever
/// decodes must re-encode to the same detail.
int ErrorDetailsOneInput(const uint8_t* data, size_t size);

/// A page token as a client sends it (server/src/page_token.hpp), for ListJobs with fixed filters:
/// only INVALID_ARGUMENT or two cursor fields; what decodes re-encodes to the same fields, and is
/// refused with other filters or for another RPC.
int PageTokenOneInput(const uint8_t* data, size_t size);

}  // namespace hdmap::fuzz
