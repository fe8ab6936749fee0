// hdmap::testing::S3ServerFile: what the throw-away S3 server of the tests wrote about itself
// (`tools/s3-test.sh start`, started by ctest as the fixture "s3"; its directory is
// HDMAP_TEST_S3_DIR): "endpoint", "access_key", "secret_key". Not finding it is an error, never a
// skip: run the tests through ctest, or start it by hand with `tools/s3-test.sh start <that dir>`.
#pragma once

#include <fstream>
#include <stdexcept>
#include <string>

namespace hdmap::testing {

inline std::string S3ServerFile(const std::string& name) {
  const std::string path = std::string(HDMAP_TEST_S3_DIR) + "/" + name;
  std::ifstream f(path);
  std::string line;
  if (!std::getline(f, line) || line.empty()) {
    throw std::runtime_error("no S3 test server (" + path + " missing): run through ctest, or tools/s3-test.sh start " +
                             std::string(HDMAP_TEST_S3_DIR));
  }
  return line;
}

}  // namespace hdmap::testing
