#include "hdmap/server/map_service.hpp"

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>

#include <chrono>

#include "hdmap/v1/map_service.grpc.pb.h"
#include "hdmap/version.hpp"

namespace hdmap::server {
namespace {

int64_t NowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

class MapServiceImpl final : public hdmap::v1::MapService::CallbackService {
 public:
  MapServiceImpl() : start_ns_(NowNs()) {}

  grpc::ServerUnaryReactor* GetServerInfo(grpc::CallbackServerContext* ctx,
                                          const hdmap::v1::GetServerInfoRequest* /*req*/,
                                          hdmap::v1::GetServerInfoResponse* resp) override {
    resp->set_version(hdmap::kVersion);
    resp->set_start_time_ns(start_ns_);
    resp->add_features("ndt");
    auto* reactor = ctx->DefaultReactor();
    reactor->Finish(grpc::Status::OK);
    return reactor;
  }

 private:
  int64_t start_ns_;
};

}  // namespace

grpc::Status ToGrpcStatus(const Status& s) {
  if (s.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(static_cast<int>(s.code())), s.message());
}

struct MapServer::State {
  MapServiceImpl service;
  std::unique_ptr<grpc::Server> server;
};

Result<std::unique_ptr<MapServer>> MapServer::Start(const ServerConfig& config) {
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  std::unique_ptr<MapServer> s(new MapServer());
  s->state_ = std::make_unique<State>();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(config.listen_address, grpc::InsecureServerCredentials(), &s->port_);
  builder.RegisterService(&s->state_->service);
  s->state_->server = builder.BuildAndStart();
  if (!s->state_->server || s->port_ == 0) {
    return Status::Unavailable("cannot listen on " + config.listen_address);
  }
  s->state_->server->GetHealthCheckService()->SetServingStatus(true);
  return s;
}

MapServer::~MapServer() { Shutdown(); }

void MapServer::Shutdown(int deadline_ms) {
  if (state_ && state_->server) {
    state_->server->Shutdown(std::chrono::system_clock::now() + std::chrono::milliseconds(deadline_ms));
    state_->server->Wait();
    state_->server.reset();
  }
}

void MapServer::Wait() {
  if (state_ && state_->server) state_->server->Wait();
}

}  // namespace hdmap::server
