#include "hdmap/client/map_client.hpp"

#include <grpcpp/grpcpp.h>

#include <chrono>

#include "hdmap/v1/map_service.grpc.pb.h"

namespace hdmap::client {
namespace {

Status FromGrpc(const grpc::Status& s) {
  if (s.ok()) return Status::Ok();
  if (s.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED) {
    return Status::Unavailable("deadline exceeded: " + s.error_message());
  }
  return Status(static_cast<StatusCode>(static_cast<int>(s.error_code())), s.error_message());
}

}  // namespace

struct MapClient::State {
  ClientConfig config;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<hdmap::v1::MapService::Stub> stub;

  void SetDeadline(grpc::ClientContext& ctx) const {
    ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::milliseconds(config.deadline_ms));
  }
};

std::unique_ptr<MapClient> MapClient::Connect(const std::string& address, const ClientConfig& config) {
  std::unique_ptr<MapClient> c(new MapClient());
  c->state_ = std::make_unique<State>();
  c->state_->config = config;
  c->state_->channel = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  c->state_->stub = hdmap::v1::MapService::NewStub(c->state_->channel);
  return c;
}

MapClient::~MapClient() = default;

Result<ServerInfo> MapClient::GetServerInfo() {
  grpc::ClientContext ctx;
  state_->SetDeadline(ctx);
  hdmap::v1::GetServerInfoRequest req;
  hdmap::v1::GetServerInfoResponse resp;
  HDMAP_RETURN_IF_ERROR(FromGrpc(state_->stub->GetServerInfo(&ctx, req, &resp)).WithContext("GetServerInfo"));
  ServerInfo info;
  info.version = resp.version();
  info.start_time_ns = resp.start_time_ns();
  info.features.assign(resp.features().begin(), resp.features().end());
  return info;
}

}  // namespace hdmap::client
