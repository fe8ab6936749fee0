// The service's error model: ToGrpcStatus carries the detail as google.rpc.Status details, and
// InferField names the request field an INVALID_ARGUMENT message starts with, only when it is one.
#include <gtest/gtest.h>

#include "hdmap/errordetails/error_details.hpp"
#include "hdmap/server/map_service.hpp"
#include "hdmap/v1/map_service.pb.h"

namespace hdmap::server {
namespace {

TEST(ErrorModel, InferFieldNamesARequestFieldAndNothingElse) {
  const auto* list = v1::ListChangeReportsRequest::descriptor();
  auto field = [&](const Status& s) { return s.detail() ? s.detail()->field : std::string("-"); };
  EXPECT_EQ(field(InferField(list, Status::InvalidArgument("region.map_box.min_x is nan (must be finite)"))),
            "region.map_box.min_x");
  EXPECT_EQ(field(InferField(list, Status::InvalidArgument("map_id: character '/' not allowed"))), "map_id");
  EXPECT_EQ(field(InferField(list, Status::OutOfRange("since_ns is after until_ns"))), "since_ns");
  EXPECT_EQ(field(InferField(list, Status::InvalidArgument("give exactly one of report_id or region_id"))), "-")
      << "a sentence is no field";
  EXPECT_EQ(field(InferField(list, Status::InvalidArgument("report_id: bad"))), "-") << "not a field of this request";
  EXPECT_EQ(field(InferField(list, Status::NotFound("map_id: no map 'x'"))), "-") << "only bad arguments";
  EXPECT_EQ(field(InferField(list, Status::InvalidArgument("type: x").WithField("set.explicitly"))), "set.explicitly");
  EXPECT_EQ(field(InferField(nullptr, Status::InvalidArgument("map_id: x"))), "-");
  EXPECT_EQ(field(InferField(list, Status::InvalidArgument("map_id"))), "-") << "a bare word is no sentence";
}

TEST(ErrorModel, ToGrpcStatusCarriesTheDetail) {
  const grpc::Status g = ToGrpcStatus(Status::NotFound("gone").WithResource("job", "j-1").WithReason("JOB_NOT_FOUND"));
  EXPECT_EQ(g.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(g.error_message(), "gone");
  auto d = errordetails::Decode(g.error_details());
  ASSERT_TRUE(d);
  EXPECT_EQ(d->reason, "JOB_NOT_FOUND");
  EXPECT_EQ(d->resource_type, "job");
  EXPECT_EQ(d->resource_name, "j-1");
  EXPECT_TRUE(ToGrpcStatus(Status::Ok()).ok());
  EXPECT_TRUE(ToGrpcStatus(Status::Ok()).error_details().empty());
}

}  // namespace
}  // namespace hdmap::server
