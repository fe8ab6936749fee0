// hdmap::testing::TempDir: a fresh directory under the system temp dir, removed on destruction.
#pragma once

#include <filesystem>
#include <random>
#include <string>

namespace hdmap::testing {

class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    const auto base = std::filesystem::temp_directory_path();
    for (int i = 0; i < 100; ++i) {
      auto p = base / ("hdmap-test-" + std::to_string(rd()));
      if (std::filesystem::create_directory(p)) {
        path_ = p.string();
        return;
      }
    }
    throw std::runtime_error("cannot create a temp dir");
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

/// Directory of the team's real LiDAR data (../shared/data/real beside the checkout), or "" if absent.
inline std::string RealDataDir() {
  const std::filesystem::path p = std::filesystem::path(HDMAP_SOURCE_DIR) / ".." / "shared" / "data" / "real";
  return std::filesystem::exists(p / "README.md") ? std::filesystem::canonical(p).string() : std::string();
}

}  // namespace hdmap::testing
