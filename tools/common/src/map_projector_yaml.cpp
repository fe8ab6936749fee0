#include "hdmap/tools/map_projector_yaml.hpp"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

namespace hdmap::tools {
namespace {
namespace fs = std::filesystem;
using core::ProjectorInfo;
}  // namespace

Result<ProjectorInfo> ReadProjectorInfoFile(const std::string& path) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (ec || !fs::exists(st)) return Status::NotFound(path + ": no such file");
  if (!fs::is_regular_file(st)) return Status::InvalidArgument(path + ": not a regular file");
  const auto size = fs::file_size(path, ec);
  if (ec) return Status::Unavailable(path + ": cannot stat: " + ec.message());
  if (size > kMaxProjectorInfoFileBytes) {
    return Status::InvalidArgument(path + ": " + std::to_string(size) + " bytes is larger than the " +
                                   std::to_string(kMaxProjectorInfoFileBytes) + "-byte limit for " +
                                   kProjectorInfoFileName);
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::Unavailable(path + ": cannot open for reading");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return Status::Unavailable(path + ": read error");
  auto info = ParseProjectorInfoYaml(ss.str());
  if (!info.ok()) return info.status().WithContext(path);
  return info;
}

Result<ProjectorInfo> ReadProjectorInfoFromMapDir(const std::string& map_dir) {
  return ReadProjectorInfoFile((fs::path(map_dir) / kProjectorInfoFileName).string());
}

Status WriteProjectorInfoFile(const std::string& path, const ProjectorInfo& info) {
  const Status valid = core::ValidateProjectorInfo(info);
  if (!valid.ok()) return valid.WithContext("refusing to write " + path);
  const std::string text = ProjectorInfoToYaml(info);
  const std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return Status::Unavailable(tmp + ": cannot open for writing");
    out << text;
    out.flush();
    if (!out) return Status::Unavailable(tmp + ": write error");
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    const std::string reason = ec.message();
    fs::remove(tmp, ec);
    return Status::Unavailable(path + ": cannot rename the temporary file into place: " + reason);
  }
  return Status::Ok();
}

}  // namespace hdmap::tools
