// Internal (core/src only): deterministic chunked parallel loops for the ray-casting modules.
// Work is cut into fixed-size chunks by index; each chunk writes only its own output slot and the
// caller reduces the slots in chunk order, so results never depend on the thread count or on how
// TBB schedules the chunks.
#pragma once

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <cstddef>

namespace hdmap::core::internal {

/// Runs fn(chunk) for chunk in [0, num_chunks): inline for one thread or one chunk, else on a TBB
/// arena of `threads` threads (0 = all cores).
template <typename Fn>
void ForEachChunk(size_t num_chunks, int threads, Fn&& fn) {
  if (threads == 1 || num_chunks <= 1) {
    for (size_t i = 0; i < num_chunks; ++i) fn(i);
    return;
  }
  tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
  arena.execute([&] {
    tbb::parallel_for(tbb::blocked_range<size_t>(0, num_chunks, 1), [&](const tbb::blocked_range<size_t>& r) {
      for (size_t i = r.begin(); i != r.end(); ++i) fn(i);
    });
  });
}

inline size_t NumChunks(size_t n, size_t chunk) { return (n + chunk - 1) / chunk; }

}  // namespace hdmap::core::internal
