// hdmap's error model on the wire (hdmap/errordetails): what the server encodes is what a
// google.rpc.Status reader sees (ErrorInfo, BadRequest, ResourceInfo, RetryInfo), the client's
// decoder gives the detail back, and hostile bytes never crash it.
#include <gtest/gtest.h>

#include <random>

#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "hdmap/errordetails/error_details.hpp"

namespace hdmap {
namespace {

TEST(ErrorDetails, EncodesTheStandardDetailsAGoogleRpcReaderUnderstands) {
  const Status s =
      Status::NotFound("map_id: no map 'x'").WithReason("MAP_NOT_FOUND").WithResource("map", "x").WithField("map_id");
  google::rpc::Status st;
  ASSERT_TRUE(st.ParseFromString(errordetails::Encode(s)));
  EXPECT_EQ(st.code(), 5);
  EXPECT_EQ(st.message(), "map_id: no map 'x'");
  ASSERT_EQ(st.details_size(), 3);
  google::rpc::ErrorInfo info;
  ASSERT_TRUE(st.details(0).UnpackTo(&info));
  EXPECT_EQ(info.reason(), "MAP_NOT_FOUND");
  EXPECT_EQ(info.domain(), "hdmap.v1");
  EXPECT_EQ(info.metadata().at("resource_name"), "x");
  google::rpc::BadRequest bad;
  ASSERT_TRUE(st.details(1).UnpackTo(&bad));
  ASSERT_EQ(bad.field_violations_size(), 1);
  EXPECT_EQ(bad.field_violations(0).field(), "map_id");
  google::rpc::ResourceInfo res;
  ASSERT_TRUE(st.details(2).UnpackTo(&res));
  EXPECT_EQ(res.resource_type(), "map");
  EXPECT_EQ(res.resource_name(), "x");
}

TEST(ErrorDetails, EveryErrorHasAReasonAndRetryableOnesARetryDelay) {
  google::rpc::Status st;
  ASSERT_TRUE(st.ParseFromString(errordetails::Encode(Status::InvalidArgument("bad"))));
  ASSERT_EQ(st.details_size(), 1);
  google::rpc::ErrorInfo info;
  ASSERT_TRUE(st.details(0).UnpackTo(&info));
  EXPECT_EQ(info.reason(), "INVALID_ARGUMENT") << "no reason given: the code's name";
  for (const Status& s : {Status::Unavailable("down"), Status::ResourceExhausted("full")}) {
    auto d = errordetails::Decode(errordetails::Encode(s, 1500));
    ASSERT_TRUE(d);
    EXPECT_EQ(d->retry_after_ms, 1500) << s.ToString();
  }
  auto explicit_delay = errordetails::Decode(errordetails::Encode(Status::Unavailable("x").WithRetryAfterMs(250)));
  EXPECT_EQ(explicit_delay->retry_after_ms, 250);
  EXPECT_EQ(errordetails::Decode(errordetails::Encode(Status::Internal("x")))->retry_after_ms, 0);
  EXPECT_EQ(errordetails::Encode(Status::Ok()), "");
}

TEST(ErrorDetails, DecodeGivesTheDetailBackAndIgnoresOtherDomains) {
  const Status s = Status::InvalidArgument("region.map_box.min_x is nan")
                       .WithField("region.map_box.min_x")
                       .WithReason("FIELD_INVALID");
  int code = 0;
  auto d = errordetails::Decode(errordetails::Encode(s), &code);
  ASSERT_TRUE(d);
  EXPECT_EQ(code, 3);
  EXPECT_EQ(*d, *s.detail());
  google::rpc::Status other;
  other.set_code(5);
  google::rpc::ErrorInfo foreign;
  foreign.set_reason("SOMETHING");
  foreign.set_domain("example.com");
  other.add_details()->PackFrom(foreign);
  auto f = errordetails::Decode(other.SerializeAsString());
  ASSERT_TRUE(f);
  EXPECT_EQ(f->reason, "") << "another domain's reason is not hdmap's";
}

TEST(ErrorDetails, HostileBytesNeverCrashTheDecoder) {
  EXPECT_FALSE(errordetails::Decode(""));
  EXPECT_FALSE(errordetails::Decode("\xff\xff\xff\xff\x0f"));
  const std::string good = errordetails::Encode(
      Status::NotFound("x").WithReason("R").WithField("f").WithResource("map", "m").WithRetryAfterMs(5));
  std::mt19937 rng(7);
  int decoded = 0;
  for (int i = 0; i < 2000; ++i) {  // truncations and byte flips of a real encoding
    std::string b = good.substr(0, rng() % (good.size() + 1));
    if (!b.empty() && (i & 1)) b[rng() % b.size()] = static_cast<char>(rng());
    if (errordetails::Decode(b)) ++decoded;
  }
  EXPECT_GT(decoded, 0);
  google::rpc::Status huge_delay;
  google::rpc::RetryInfo retry;
  retry.mutable_retry_delay()->set_seconds(-5);
  huge_delay.add_details()->PackFrom(retry);
  EXPECT_EQ(errordetails::Decode(huge_delay.SerializeAsString())->retry_after_ms, 0) << "a negative delay is ignored";
}

TEST(ErrorDetails, ContextKeepsTheDetail) {
  const Status s = Status::NotFound("no job").WithResource("job", "j1").WithContext("GetJob");
  ASSERT_NE(s.detail(), nullptr);
  EXPECT_EQ(s.message(), "GetJob: no job");
  EXPECT_EQ(s.detail()->resource_name, "j1");
  EXPECT_EQ(Status::Ok().WithField("x").detail(), nullptr) << "OK carries no detail";
}

}  // namespace
}  // namespace hdmap
