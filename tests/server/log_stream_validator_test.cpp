// LogStreamValidator: a real drive log (written with LogWriter) fed in arbitrary pieces passes;
// bad bytes fail with the field named and leave the validator unchanged; checkpoints resume.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "log_stream_validator.hpp"
#include "service_fixtures.hpp"

namespace {

using hdmap::StatusCode;
using hdmap::server::ExpectedLog;
using hdmap::server::LogStreamValidator;
namespace t = hdmap::testing;

class LogStreamValidatorTest : public ::testing::Test {
 protected:
  std::string Log(size_t frames, const std::function<void(hdmap::v1::DriveLogFrame&)>& tweak = nullptr,
                  const std::string& vehicle = "veh-7") {
    const std::string path = dir_.path() + "/log" + std::to_string(n_++) + ".hdlog";
    t::WriteDriveLog(path, t::LogHeader("log-1", vehicle, "map-a"), frames, 300, 3, tweak);
    return t::ReadFileBytes(path);
  }
  ExpectedLog Expect(uint64_t size, const std::string& caller = "") {
    return ExpectedLog{"log-1", "veh-7", "map-a", caller, size};
  }
  t::TempDir dir_;
  int n_ = 0;
  hdmap::storage::FrameLimits limits_;
};

TEST_F(LogStreamValidatorTest, AcceptsARealLogInRandomPieces) {
  const std::string bytes = Log(12);
  for (uint32_t seed : {1u, 2u, 3u}) {
    LogStreamValidator v(limits_, 64 << 20, Expect(bytes.size()));
    std::mt19937 rng(seed);
    std::uniform_int_distribution<size_t> piece(1, 9000);
    size_t off = 0;
    while (off < bytes.size()) {
      const size_t n = std::min(piece(rng), bytes.size() - off);
      ASSERT_TRUE(v.Feed(std::string_view(bytes).substr(off, n)).ok()) << off;
      v.Commit();
      off += n;
      EXPECT_EQ(v.offset(), off);
      EXPECT_LE(v.boundary(), off);
    }
    EXPECT_TRUE(v.complete());
    EXPECT_EQ(v.frames(), 12u);
  }
}

TEST_F(LogStreamValidatorTest, NanFixFailsNamingTheFieldAndChangesNothing) {
  const std::string bytes = Log(6, [](hdmap::v1::DriveLogFrame& f) {
    if (f.index() == 4) f.mutable_gnss()->set_latitude_deg(std::nan(""));
  });
  LogStreamValidator v(limits_, 64 << 20, Expect(bytes.size()));
  const size_t half = bytes.size() / 2;
  ASSERT_TRUE(v.Feed(std::string_view(bytes).substr(0, half)).ok());
  v.Commit();
  const uint64_t before = v.offset(), boundary = v.boundary();
  auto s = v.Feed(std::string_view(bytes).substr(half));
  ASSERT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("gnss.latitude_deg"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("frame 4"), std::string::npos) << s.message();
  EXPECT_EQ(v.offset(), before);
  EXPECT_EQ(v.boundary(), boundary);
  EXPECT_FALSE(v.complete());
}

TEST_F(LogStreamValidatorTest, AbsurdTimestampAndTooManyPointsFail) {
  const std::string old = Log(3, [](hdmap::v1::DriveLogFrame& f) { f.set_timestamp_ns(1000); });
  LogStreamValidator v(limits_, 64 << 20, Expect(old.size()));
  auto s = v.Feed(old);
  ASSERT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("timestamp_ns"), std::string::npos) << s.message();

  const std::string ok = Log(3);
  hdmap::storage::FrameLimits tight = limits_;
  tight.max_points = 100;  // limits.max_points_per_frame
  LogStreamValidator w(tight, 64 << 20, Expect(ok.size()));
  s = w.Feed(ok);
  ASSERT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("points"), std::string::npos) << s.message();
}

TEST_F(LogStreamValidatorTest, OversizedFrameChunkFails) {
  const std::string bytes = Log(2);
  LogStreamValidator v(limits_, 1024, Expect(bytes.size()));  // frames are ~5 KB
  auto s = v.Feed(bytes);
  ASSERT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("max_frame_bytes"), std::string::npos) << s.message();
}

TEST_F(LogStreamValidatorTest, HeaderMustMatchTheUploadAndTheVehicleToken) {
  const std::string other = Log(2, nullptr, "veh-9");
  LogStreamValidator as_vehicle(limits_, 64 << 20, Expect(other.size(), "veh-7"));
  EXPECT_EQ(as_vehicle.Feed(other).code(), StatusCode::kPermissionDenied);
  LogStreamValidator as_admin(limits_, 64 << 20, Expect(other.size()));
  auto s = as_admin.Feed(other);
  EXPECT_EQ(s.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("vehicle_id"), std::string::npos);
}

TEST_F(LogStreamValidatorTest, CorruptBytesAndTrailingDataFail) {
  std::string bytes = Log(3);
  std::string flipped = bytes;
  flipped[flipped.size() / 2] ^= 0x40;
  LogStreamValidator v(limits_, 64 << 20, Expect(flipped.size()));
  EXPECT_EQ(v.Feed(flipped).code(), StatusCode::kDataLoss);
  std::string trailing = bytes + "X";
  LogStreamValidator w(limits_, 64 << 20, Expect(trailing.size()));
  EXPECT_EQ(w.Feed(trailing).code(), StatusCode::kInvalidArgument);
  LogStreamValidator n(limits_, 64 << 20, Expect(bytes.size()));
  EXPECT_EQ(n.Feed("NOTALOG!NOTALOG!").code(), StatusCode::kInvalidArgument);
  // More bytes than announced.
  LogStreamValidator small(limits_, 64 << 20, Expect(bytes.size() - 1));
  EXPECT_EQ(small.Feed(bytes).code(), StatusCode::kInvalidArgument);
}

TEST_F(LogStreamValidatorTest, CheckpointResumesAtTheLastChunkBoundary) {
  const std::string bytes = Log(10);
  LogStreamValidator v(limits_, 64 << 20, Expect(bytes.size()));
  const size_t cut = bytes.size() * 6 / 10;
  ASSERT_TRUE(v.Feed(std::string_view(bytes).substr(0, cut)).ok());
  v.Commit();
  const std::string ckpt = v.Checkpoint();
  const uint64_t boundary = v.boundary();
  ASSERT_GT(boundary, 0u);
  ASSERT_LE(boundary, cut);

  LogStreamValidator r(limits_, 64 << 20, Expect(bytes.size()));
  ASSERT_TRUE(r.Restore(ckpt).ok());
  EXPECT_EQ(r.offset(), boundary);
  ASSERT_TRUE(r.Feed(std::string_view(bytes).substr(boundary)).ok());
  r.Commit();
  EXPECT_TRUE(r.complete());
  EXPECT_EQ(r.frames(), 10u);
  // A damaged or foreign checkpoint is refused.
  EXPECT_EQ(r.Restore("{not json").code(), StatusCode::kDataLoss);
  LogStreamValidator other(limits_, 64 << 20, ExpectedLog{"log-2", "veh-7", "map-a", "", bytes.size()});
  EXPECT_EQ(other.Restore(ckpt).code(), StatusCode::kDataLoss);
}

}  // namespace
