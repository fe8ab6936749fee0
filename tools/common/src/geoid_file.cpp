#include "hdmap/tools/geoid_file.hpp"

#include <GeographicLib/Geoid.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <exception>
#include <filesystem>
#include <mutex>
#include <optional>

namespace hdmap::tools {
namespace {

namespace fs = std::filesystem;

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

class GeographicLibGeoid final : public core::GeoidModel {
 public:
  GeographicLibGeoid(std::unique_ptr<GeographicLib::Geoid> geoid, bool locked, std::string description)
      : geoid_(std::move(geoid)), locked_(locked), description_(std::move(description)) {}

  Result<double> GeoidHeightM(double lat_deg, double lon_deg) const override {
    if (!std::isfinite(lat_deg) || !std::isfinite(lon_deg) || std::abs(lat_deg) > 90.0) {
      return Status::InvalidArgument("geoid lookup needs a finite latitude in [-90, 90] and a finite longitude");
    }
    try {
      std::optional<std::lock_guard<std::mutex>> lock;
      if (locked_) lock.emplace(mu_);  // GeographicLib::Geoid's file cache is not thread-safe
      return (*geoid_)(lat_deg, lon_deg);
    } catch (const std::exception& e) {
      return Status::DataLoss("geoid " + description_ + ": " + e.what());
    }
  }

  std::string Description() const override { return description_; }

 private:
  std::unique_ptr<GeographicLib::Geoid> geoid_;
  bool locked_;
  std::string description_;
  mutable std::mutex mu_;  // Guards geoid_'s internal cache when locked_.
};

}  // namespace

Result<std::shared_ptr<const core::GeoidModel>> LoadEgm2008GeoidFile(const std::string& pgm_path,
                                                                     const GeoidFileOptions& options) {
  const fs::path p(pgm_path);
  if (p.extension() != ".pgm") {
    return Status::InvalidArgument("geoid file '" + pgm_path +
                                   "' must be a GeographicLib .pgm grid (e.g. egm2008-1.pgm)");
  }
  std::error_code ec;
  if (!fs::is_regular_file(p, ec)) {
    return Status::NotFound("geoid file '" + pgm_path +
                            "' not found. Debian ships no geoid data: install it with "
                            "`geographiclib-get-geoids egm2008-1` and configure the path of the .pgm file");
  }
  // GeographicLib::Geoid takes a model name and a directory and opens <dir>/<name>.pgm.
  const std::string name = p.stem().string();
  const std::string dir = p.has_parent_path() ? p.parent_path().string() : std::string(".");
  std::unique_ptr<GeographicLib::Geoid> geoid;
  try {
    geoid = std::make_unique<GeographicLib::Geoid>(name, dir, options.cubic, options.load_into_memory);
  } catch (const std::exception& e) {
    return Status::DataLoss("geoid file '" + pgm_path + "' is not a valid GeographicLib geoid grid: " + e.what());
  }
  const std::string description = geoid->Description();
  if (Lower(name).rfind("egm2008", 0) != 0 && Lower(description).find("egm2008") == std::string::npos) {
    return Status::FailedPrecondition("geoid file '" + pgm_path + "' (\"" + description +
                                      "\") is not an EGM2008 grid; the map's vertical_datum is EGM2008");
  }
  return std::shared_ptr<const core::GeoidModel>(
      std::make_shared<GeographicLibGeoid>(std::move(geoid), !options.load_into_memory, name + " (" + pgm_path + ")"));
}

Result<core::MapProjector> CreateMapProjector(const core::ProjectorInfo& info, const std::string& geoid_pgm_path,
                                              const GeoidFileOptions& options) {
  std::shared_ptr<const core::GeoidModel> geoid;
  if (info.vertical_datum == core::VerticalDatum::kEgm2008 && !geoid_pgm_path.empty()) {
    HDMAP_ASSIGN_OR_RETURN(geoid, LoadEgm2008GeoidFile(geoid_pgm_path, options));
  }
  return core::MapProjector::Create(info, std::move(geoid));
}

}  // namespace hdmap::tools
