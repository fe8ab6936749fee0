// StreamReactor<Base>: the lifecycle every streaming handler shares, whatever its direction
// (grpc::ServerReadReactor, ServerWriteReactor, ServerBidiReactor): the access log line, exactly
// one Finish, admission (authentication and a usable store), the client's cancellation, server
// shutdown, and blocking work posted to the executor. Handlers that wait for the client's next
// message also register for shutdown (StoppableStream) so that a stopping server ends them while
// they wait; one message in flight at a time.
#pragma once

#include <atomic>
#include <functional>
#include <mutex>

#include "service.hpp"

namespace hdmap::server {

template <typename Base>
class StreamReactor : public Base {
 public:
  StreamReactor(ServiceContext* c, grpc::CallbackServerContext* ctx, const char* rpc) : c_(c) {
    call_ = c_->StartCall(ctx, rpc);
  }
  void OnCancel() override { cancelled_.store(true); }

 protected:
  // Authenticates and checks the store; on error finishes the call and returns false.
  bool Admit(grpc::CallbackServerContext* ctx, Rpc rpc) {
    auto p = c_->Authenticate(ctx, rpc);
    Status s = p.ok() ? c_->RequireStore() : p.status();
    if (!s.ok()) {
      FinishOnce(s);
      return false;
    }
    principal_ = *p;
    call_.principal = principal_.name;
    return true;
  }
  void FinishOnce(const Status& s) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (finished_) return;
      finished_ = true;
    }
    this->Finish(c_->LogFinish(call_, s));
  }
  // Finishes when the client cancelled or the server stops; returns true then.
  bool Interrupted() {
    if (cancelled_.load()) {
      FinishOnce(Status::Cancelled("cancelled by the client"));
      return true;
    }
    if (c_->stopping.load()) {
      FinishOnce(Status::Unavailable("server shutting down"));
      return true;
    }
    return false;
  }
  void Post(std::function<void()> f) {
    if (!c_->executor->Post(std::move(f))) FinishOnce(Status::Unavailable("server shutting down"));
  }
  // The next poll: after watch.poll_interval_ms, or as soon as the store changes.
  void PostAfterPoll(std::function<void()> f) {
    if (!c_->LookAgain(std::move(f))) FinishOnce(Status::Unavailable("server shutting down"));
  }

  // --- for handlers that read the client's messages ---
  // Registers `self` to be stopped on shutdown; false (and finished with UNAVAILABLE) when the
  // server is already stopping. Call UnregisterForShutdown from OnDone.
  bool RegisterForShutdown(StoppableStream* self) {
    c_->RegisterStream(self);
    registered_ = true;
    if (c_->stopping.load()) {
      FinishOnce(Status::Unavailable("server shutting down"));
      return false;
    }
    return true;
  }
  void UnregisterForShutdown(StoppableStream* self) {
    if (registered_) c_->UnregisterStream(self);
  }
  // Starts reading the next message unless the call is finished.
  template <typename Request>
  void ReadNext(Request* req) {
    std::lock_guard<std::mutex> lock(mu_);
    if (finished_) return;
    reading_ = true;
    this->StartRead(req);
  }
  // Starts writing `resp` unless the call is finished.
  template <typename Response>
  void WriteNext(const Response* resp) {
    std::lock_guard<std::mutex> lock(mu_);
    if (finished_) return;
    this->StartWrite(resp);
  }
  // In OnReadDone: the read is over; false when the call finished meanwhile (nothing to do).
  bool ReadDone() {
    std::lock_guard<std::mutex> lock(mu_);
    if (finished_) return false;
    reading_ = false;
    return true;
  }
  // StopNow's body: finishes with `why()` if the call waits for a message. A message being
  // handled is not interrupted: the handler checks `c_->stopping` when it is done.
  void StopIfReading(const std::function<Status()>& why) {
    Status s;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (finished_ || !reading_) return;
      finished_ = true;
      s = why();
    }
    this->Finish(c_->LogFinish(call_, s));
  }

  ServiceContext* c_;
  CallLog call_;
  Principal principal_;
  std::atomic<bool> cancelled_{false};

 private:
  std::mutex mu_;
  bool finished_ = false;  // Guarded by mu_
  bool reading_ = false;   // Guarded by mu_
  bool registered_ = false;
};

}  // namespace hdmap::server
