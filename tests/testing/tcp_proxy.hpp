// hdmap::testing::TcpProxy: a real TCP forwarder on 127.0.0.1 that can drop every connection at
// an exact number of client->server bytes, to test what a dropped connection does to a stream
// (uploads resume). Not a fake: bytes go through real sockets both ways.
#pragma once

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <list>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>

namespace hdmap::testing {

class TcpProxy {
 public:
  explicit TcpProxy(int target_port) : target_port_(target_port) {
    listen_fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    int one = 1;
    ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    if (::bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0 || ::listen(listen_fd_, 64) != 0) {
      throw std::runtime_error("TcpProxy: cannot listen");
    }
    socklen_t len = sizeof(a);
    ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&a), &len);
    port_ = ntohs(a.sin_port);
    accept_thread_ = std::thread([this] { AcceptLoop(); });
  }
  ~TcpProxy() {
    stop_.store(true);
    ::shutdown(listen_fd_, SHUT_RDWR);
    ::close(listen_fd_);
    if (accept_thread_.joinable()) accept_thread_.join();
    std::lock_guard<std::mutex> lock(mu_);
    for (auto& t : conns_) {
      if (t.joinable()) t.join();
    }
  }
  TcpProxy(const TcpProxy&) = delete;
  TcpProxy& operator=(const TcpProxy&) = delete;

  int port() const { return port_; }
  /// After `bytes` more client->server bytes have been forwarded, every open connection is cut
  /// (once). New connections are forwarded normally.
  void CutAfter(int64_t bytes) { budget_.store(bytes); }
  void CutNow() { epoch_.fetch_add(1); }
  /// While down, open connections are cut and new ones closed at once (an outage of the target).
  void SetDown(bool down) {
    down_.store(down);
    if (down) CutNow();
  }
  /// The next `n` connections are answered "HTTP/1.1 500" (an S3 server's InternalError) once
  /// their request headers arrived, and closed; later ones are forwarded again.
  void FailHttpRequests(int n) { http_errors_.store(n); }
  int http_errors_left() const { return http_errors_.load(); }
  /// While stalled, new connections are accepted and read but never answered (a hung server).
  void SetStalled(bool stalled) { stalled_.store(stalled); }
  int accepted() const { return accepted_.load(); }
  int cuts() const { return cuts_.load(); }
  uint64_t forwarded_to_server() const { return to_server_.load(); }

 private:
  void AcceptLoop() {
    while (!stop_.load()) {
      const int c = ::accept(listen_fd_, nullptr, nullptr);
      if (c < 0) {
        if (stop_.load()) return;
        continue;
      }
      if (down_.load()) {
        ::close(c);
        continue;
      }
      if (stalled_.load()) {
        std::lock_guard<std::mutex> lock(mu_);
        conns_.emplace_back([this, c] { Stall(c); });
        continue;
      }
      if (http_errors_.fetch_sub(1) > 0) {
        std::lock_guard<std::mutex> lock(mu_);
        conns_.emplace_back([c] { Answer500(c); });
        continue;
      }
      http_errors_.store(std::max(0, http_errors_.load()));
      const int s = ::socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in a{};
      a.sin_family = AF_INET;
      a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      a.sin_port = htons(static_cast<uint16_t>(target_port_));
      if (::connect(s, reinterpret_cast<sockaddr*>(&a), sizeof(a)) != 0) {
        ::close(c);
        ::close(s);
        continue;
      }
      accepted_.fetch_add(1);
      std::lock_guard<std::mutex> lock(mu_);
      conns_.emplace_back([this, c, s] { Pump(c, s); });
    }
  }

  // Forwards both directions until either side closes, the proxy stops or a cut happens.
  void Pump(int client, int server) {
    const uint64_t my_epoch = epoch_.load();
    char buf[1 << 16];
    pollfd fds[2] = {{client, POLLIN, 0}, {server, POLLIN, 0}};
    bool open = true;
    while (open && !stop_.load() && epoch_.load() == my_epoch) {
      const int r = ::poll(fds, 2, 20);
      if (r < 0) break;
      for (int i = 0; i < 2 && open; ++i) {
        if (!(fds[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
        const ssize_t n = ::recv(fds[i].fd, buf, sizeof(buf), 0);
        if (n <= 0) {
          open = false;
          break;
        }
        ssize_t send_n = n;
        bool cut = false;
        if (i == 0) {
          const int64_t b = budget_.load();
          if (b >= 0) {
            if (n >= b) {
              send_n = static_cast<ssize_t>(b);
              cut = true;
              budget_.store(-1);
            } else {
              budget_.fetch_sub(n);
            }
          }
          to_server_.fetch_add(static_cast<uint64_t>(send_n));
        }
        if (!SendAll(fds[1 - i].fd, buf, static_cast<size_t>(send_n))) open = false;
        if (cut) {
          cuts_.fetch_add(1);
          epoch_.fetch_add(1);
          open = false;
        }
      }
    }
    ::shutdown(client, SHUT_RDWR);
    ::shutdown(server, SHUT_RDWR);
    ::close(client);
    ::close(server);
  }

  // Reads the request's headers (the body, if any, is left unread) and answers 500.
  static void Answer500(int c) {
    std::string got;
    char buf[4096];
    while (got.find("\r\n\r\n") == std::string::npos && got.size() < (1u << 16)) {
      pollfd p{c, POLLIN, 0};
      if (::poll(&p, 1, 2000) <= 0) break;
      const ssize_t n = ::recv(c, buf, sizeof(buf), 0);
      if (n <= 0) break;
      got.append(buf, static_cast<size_t>(n));
    }
    const std::string body =
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?><Error><Code>InternalError</Code>"
        "<Message>injected by the test proxy</Message></Error>";
    const std::string reply =
        "HTTP/1.1 500 Internal Server Error\r\nContent-Type: application/xml\r\n"
        "Content-Length: " +
        std::to_string(body.size()) + "\r\nConnection: close\r\n\r\n" + body;
    SendAll(c, reply.data(), reply.size());
    ::shutdown(c, SHUT_RDWR);
    ::close(c);
  }

  // Reads and drops whatever arrives until the stall ends or the proxy stops.
  void Stall(int c) {
    char buf[1 << 14];
    while (!stop_.load() && stalled_.load()) {
      pollfd p{c, POLLIN, 0};
      const int r = ::poll(&p, 1, 20);
      if (r < 0) break;
      if (r > 0 && ::recv(c, buf, sizeof(buf), 0) <= 0) break;
    }
    ::shutdown(c, SHUT_RDWR);
    ::close(c);
  }

  static bool SendAll(int fd, const char* p, size_t n) {
    while (n > 0) {
      const ssize_t w = ::send(fd, p, n, MSG_NOSIGNAL);
      if (w <= 0) return false;
      p += w;
      n -= static_cast<size_t>(w);
    }
    return true;
  }

  int target_port_;
  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<bool> stop_{false};
  std::atomic<int64_t> budget_{-1};
  std::atomic<uint64_t> epoch_{0};
  std::atomic<bool> down_{false};
  std::atomic<bool> stalled_{false};
  std::atomic<int> http_errors_{0};
  std::atomic<int> accepted_{0}, cuts_{0};
  std::atomic<uint64_t> to_server_{0};
  std::thread accept_thread_;
  std::mutex mu_;
  std::list<std::thread> conns_;  // Guarded by mu_
};

}  // namespace hdmap::testing
