// hdmap::testing::PgServer: a throw-away PostgreSQL server of the test's own (tools/pg-test.sh in
// a directory named after the process), not the shared ctest fixture's, so that the test may
// pause and resume it (an outage) without disturbing other tests. Stopped on destruction.
#pragma once

#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <string>

namespace hdmap::testing {

class PgServer {
 public:
  explicit PgServer(const std::string& tag = "outage")
      : dir_("/tmp/hdmap-pg-" + tag + "-" + std::to_string(::getpid())) {
    ok_ = Run("start");
  }
  ~PgServer() { (void)Run("stop"); }
  PgServer(const PgServer&) = delete;
  PgServer& operator=(const PgServer&) = delete;

  /// tools/pg-test.sh CMD (start, stop, pause, resume) on this server; true on success.
  bool Run(const std::string& cmd) {
    const std::string line = std::string(HDMAP_SOURCE_DIR) + "/tools/pg-test.sh " + cmd + " " + dir_ + " >/dev/null";
    return std::system(line.c_str()) == 0;
  }
  bool ok() const { return ok_; }
  std::string url() const {
    std::ifstream f(dir_ + "/url");
    std::string u;
    std::getline(f, u);
    return u;
  }

 private:
  std::string dir_;
  bool ok_ = false;
};

}  // namespace hdmap::testing
