// Small file helpers shared by the map-directory, importer and exporter code (not installed).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "hdmap/core/status.hpp"

namespace hdmap::tools::internal {

/// Reads a whole regular file of at most `max_bytes`. NOT_FOUND (missing), INVALID_ARGUMENT (not a
/// regular file, larger than max_bytes), UNAVAILABLE (read error).
Result<std::string> ReadFileBounded(const std::string& path, uint64_t max_bytes);

/// Writes `bytes` to `path` atomically: a temporary `.<name>.tmp-XXXXXX` beside it, fsync (if
/// `sync`), rename over `path`. On error nothing changes under `path`. UNAVAILABLE /
/// RESOURCE_EXHAUSTED (disk full) / NOT_FOUND (no directory).
Status WriteFileAtomic(const std::string& path, std::string_view bytes, bool sync);

/// fsyncs a directory (after renames into it). UNAVAILABLE on failure.
Status SyncDirectory(const std::string& dir);

/// Creates `dir` (and missing parents). UNAVAILABLE on failure, FAILED_PRECONDITION if it exists
/// and is not a directory.
Status MakeDirectories(const std::string& dir);

/// Regular files in `dir` whose name ends with `suffix` (case-insensitive), names only, sorted
/// naturally (digit runs compared by value: "2.pcd" < "10.pcd"). NOT_FOUND if `dir` is missing.
Result<std::vector<std::string>> ListFiles(const std::string& dir, std::string_view suffix);

/// True if `a` sorts before `b` in natural order (see ListFiles).
bool NaturalLess(const std::string& a, const std::string& b);

bool IsDirectory(const std::string& path);
bool IsRegularFile(const std::string& path);
std::string JoinPath(const std::string& dir, const std::string& name);
/// Lower-case ASCII copy.
std::string Lower(std::string s);

/// Guards yaml-cpp (which recurses per nesting level) against hostile input: INVALID_ARGUMENT if
/// flow collections ('[', '{' outside quotes and comments) nest deeper than `max_depth`, a line
/// opens more than `max_depth` block sequence entries ("- - - ..."), or a line is indented more
/// than 4 · `max_depth` columns. `what` names the file in the message.
Status CheckYamlNesting(std::string_view text, int max_depth, const std::string& what);

/// Shortest decimal text that parses back to exactly `v` (std::to_chars).
std::string FormatDouble(double v);
/// A YAML double-quoted scalar ("..." with \\, \", control characters escaped).
std::string YamlQuote(std::string_view s);

}  // namespace hdmap::tools::internal
