// hdmap::testing::ServerProcess: runs the real hdmapd (or hdmap-worker) binary as a child process
// (fork + exec), reads the port hdmapd prints with --print-port, and stops it with SIGTERM
// (graceful) or SIGKILL.
#pragma once

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace hdmap::testing {

class ServerProcess {
 public:
  /// Starts `binary args... --print-port`; stderr goes to `stderr_path`. port() is 0 when the
  /// process exited before printing a port (exit_code() then tells why). With `print_port` false
  /// (a process that serves no port: hdmap-worker), `binary args...` and no waiting.
  ServerProcess(const std::string& binary, const std::vector<std::string>& args, const std::string& stderr_path,
                bool print_port = true)
      : stderr_path_(stderr_path) {
    int out[2];
    if (::pipe(out) != 0) return;
    pid_ = ::fork();
    if (pid_ == 0) {
      ::dup2(out[1], 1);
      FILE* err = std::fopen(stderr_path.c_str(), "w");
      if (err) ::dup2(fileno(err), 2);
      ::close(out[0]);
      std::vector<std::string> all = {binary};
      all.insert(all.end(), args.begin(), args.end());
      if (print_port) all.push_back("--print-port");
      std::vector<char*> argv;
      for (auto& a : all) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execv(binary.c_str(), argv.data());
      std::_Exit(127);
    }
    ::close(out[1]);
    if (!print_port) {
      ::close(out[0]);
      return;
    }
    std::string line;
    char c;
    while (::read(out[0], &c, 1) == 1) {
      if (c == '\n') break;
      line.push_back(c);
    }
    ::close(out[0]);
    if (!line.empty()) port_ = std::stoi(line);
    if (port_ == 0) Reap(true);
  }
  ~ServerProcess() {
    if (pid_ > 0 && !reaped_) Kill();
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  int port() const { return port_; }
  std::string address() const { return "127.0.0.1:" + std::to_string(port_); }
  pid_t pid() const { return pid_; }

  /// SIGTERM and wait; returns the exit code (-signal if killed by a signal).
  int Terminate() {
    if (pid_ > 0 && !reaped_) ::kill(pid_, SIGTERM);
    return Reap(true);
  }
  int Kill() {
    if (pid_ > 0 && !reaped_) ::kill(pid_, SIGKILL);
    return Reap(true);
  }
  int exit_code() { return Reap(true); }
  /// Whether the process is still running (reaps it when it has exited).
  bool Running() { return pid_ > 0 && !reaped_ && (Reap(false), !reaped_); }
  std::string Stderr() const {
    std::ifstream in(stderr_path_);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }

 private:
  int Reap(bool block) {
    if (reaped_ || pid_ <= 0) return code_;
    int status = 0;
    if (::waitpid(pid_, &status, block ? 0 : WNOHANG) == pid_) {
      reaped_ = true;
      code_ = WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
    }
    return code_;
  }

  std::string stderr_path_;
  pid_t pid_ = -1;
  int port_ = 0;
  bool reaped_ = false;
  int code_ = -1000;
};

}  // namespace hdmap::testing
