#include <cstdlib>
#include <string>

#include "fuzz_targets.hpp"
#include "hdmap/storage/projector_yaml.hpp"

namespace hdmap::fuzz {

int ProjectorYamlOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  auto info = storage::ParseProjectorInfoYaml(text);
  if (!info.ok()) return 0;
  const std::string written = storage::ProjectorInfoToYaml(*info);
  auto again = storage::ParseProjectorInfoYaml(written);
  if (!again.ok() || storage::ProjectorInfoToYaml(*again) != written) std::abort();
  return 0;
}

}  // namespace hdmap::fuzz

#ifdef HDMAP_FUZZ_ENTRY
extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  return hdmap::fuzz::ProjectorYamlOneInput(data, size);
}
#endif
