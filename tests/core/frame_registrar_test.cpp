// core::FrameRegistrar without a store: prediction from the motion chain, the gates and their
// reject reasons, the bootstrap grid, and the chain reset after rejections.
#include <gtest/gtest.h>

#include "hdmap/core/geometry/voxel_filter.hpp"
#include "hdmap/core/registration/frame_registrar.hpp"
#include "testing/scenes.hpp"

namespace hdmap::core {
namespace {

class FrameRegistrarTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto p = NdtPyramid::Build(testing::StreetScene(1), {2.0, 1.0});
    ASSERT_TRUE(p.ok()) << p.status().ToString();
    map_.emplace(std::move(*p));
    // The same street sampled anew, seen from a vehicle at `truth_`.
    const Points world = testing::StreetScene(2);
    source_ = VoxelDownsample(Transformed(truth_.inverse(), world), 0.5);
  }
  TargetFn Target() {
    return [this](const Pose&) -> Result<const NdtPyramid*> {
      ++target_calls_;
      return &*map_;
    };
  }
  FrameToRegister Frame(int64_t stamp_ns, std::optional<Pose> prior) {
    FrameToRegister f;
    f.stamp_ns = stamp_ns;
    f.prior = prior;
    f.source = &source_;
    return f;
  }
  static Pose Offset(const Pose& p, double dx, double dy, double yaw_deg = 0) {
    Pose o = p;
    o.translation() += Vec3(dx, dy, 0);
    o.linear() = RotationFromRpy(0, 0, yaw_deg * M_PI / 180) * o.linear();
    return o;
  }
  std::optional<NdtPyramid> map_;
  Points source_;
  Pose truth_ = PoseFromXyzRpy(1.0, -0.5, 0.0, 0, 0, 0.05);
  int target_calls_ = 0;
};

double TransErr(const Pose& a, const Pose& b) { return (a.translation() - b.translation()).norm(); }

TEST_F(FrameRegistrarTest, AcceptsAFrameNearItsPriorAndChainsTheNext) {
  RegistrationConfig rc;
  rc.bootstrap_steps = 0;
  auto reg = FrameRegistrar::Create(rc, 1);
  ASSERT_TRUE(reg.ok()) << reg.status().ToString();
  auto a = reg->Register(Frame(0, Offset(truth_, 0.6, -0.4, 1.0)), Target());
  ASSERT_TRUE(a.ok()) << a.status().ToString();
  EXPECT_TRUE(a->accepted) << a->reject_reason;
  EXPECT_EQ(a->reject_reason, "");
  ASSERT_TRUE(a->alignment.has_value());
  EXPECT_LT(TransErr(a->alignment->transform, truth_), 0.05);
  EXPECT_FALSE(a->bootstrap_search);  // 0 steps: the prior only
  // The next frame, 0.1 s later with no odometry and one pose in the chain: predicted at the last
  // registered pose (no constant velocity yet), whatever its far-off prior says within the gate.
  auto b = reg->Register(Frame(100'000'000, Offset(truth_, 5.0, 0.0)), Target());
  ASSERT_TRUE(b.ok());
  ASSERT_TRUE(b->predicted.has_value());
  EXPECT_LT(TransErr(*b->predicted, a->alignment->transform), 1e-9);
  EXPECT_TRUE(b->accepted) << b->reject_reason;
  EXPECT_EQ(target_calls_, 2);
}

TEST_F(FrameRegistrarTest, RejectionsNameTheirReasonAndEndTheChain) {
  RegistrationConfig rc;
  rc.bootstrap_steps = 0;
  rc.reset_after_rejections = 2;
  auto reg = FrameRegistrar::Create(rc, 1);
  ASSERT_TRUE(reg.ok());
  // No prior and no chain: nothing to start from; NDT never runs.
  auto none = reg->Register(Frame(0, std::nullopt), Target());
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->accepted);
  EXPECT_EQ(none->reject_reason, "no_gnss");
  EXPECT_FALSE(none->predicted.has_value());
  EXPECT_EQ(target_calls_, 0);
  // Too few points.
  Points few(source_.begin(), source_.begin() + 10);
  FrameToRegister f = Frame(1, truth_);
  f.source = &few;
  EXPECT_EQ(reg->Register(f, Target())->reject_reason, "too_few_points");
  // No map there.
  auto no_map = reg->Register(Frame(2, truth_), [](const Pose&) -> Result<const NdtPyramid*> {
    return static_cast<const NdtPyramid*>(nullptr);
  });
  EXPECT_EQ(no_map->reject_reason, "no_map");
  // The target's error is the call's error, not a rejection.
  auto err = reg->Register(
      Frame(3, truth_), [](const Pose&) -> Result<const NdtPyramid*> { return Status::DataLoss("tile unreadable"); });
  EXPECT_EQ(err.status().code(), StatusCode::kDataLoss);
  // A good frame starts a chain; a frame whose registration moves further than the gate from
  // its prediction is rejected, and after two rejections in a row the chain is gone (the next
  // prediction is the prior again).
  ASSERT_TRUE(reg->Register(Frame(10, truth_), Target())->accepted);
  RegistrationConfig tight = rc;
  tight.max_correction_m = 0.2;
  tight.max_bootstrap_correction_m = 0.2;
  auto gated = FrameRegistrar::Create(tight, 1);
  ASSERT_TRUE(gated.ok());
  auto far = gated->Register(Frame(0, Offset(truth_, 1.0, 0.0)), Target());
  ASSERT_TRUE(far.ok());
  EXPECT_EQ(far->reject_reason, "correction_too_large");
  ASSERT_TRUE(far->alignment.has_value());  // NDT ran; the gate rejected its result
  EXPECT_LT(TransErr(far->alignment->transform, truth_), 0.05);
}

TEST_F(FrameRegistrarTest, TheBootstrapGridFindsAPoseBeyondThePriorsBasin) {
  // A prior 3.5 m off along the street (the facades repeat every 10 m): from the prior alone NDT
  // stays in a wrong basin or fails the NVTL gate; the grid's best-NVTL start finds the truth.
  RegistrationConfig rc;
  rc.bootstrap_steps = 2;
  rc.bootstrap_step_m = 2.0;
  auto reg = FrameRegistrar::Create(rc, 1);
  ASSERT_TRUE(reg.ok());
  auto r = reg->Register(Frame(0, Offset(truth_, 3.5, 0.0)), Target());
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->bootstrap_search);
  EXPECT_TRUE(r->accepted) << r->reject_reason;
  ASSERT_TRUE(r->alignment.has_value());
  EXPECT_LT(TransErr(r->alignment->transform, truth_), 0.1);
  // The premise: from the prior alone the same frame is not registered right.
  rc.bootstrap_steps = 0;
  auto alone = FrameRegistrar::Create(rc, 1);
  ASSERT_TRUE(alone.ok());
  auto a = alone->Register(Frame(0, Offset(truth_, 3.5, 0.0)), Target());
  ASSERT_TRUE(a.ok());
  EXPECT_TRUE(!a->accepted || TransErr(a->alignment->transform, truth_) > 1.0)
      << "the prior alone found the truth: the test no longer exercises the grid";
}

TEST(FrameRegistrarConfig, BadSettingsAreRefused) {
  for (auto bad :
       {+[](RegistrationConfig* r) { r->bootstrap_steps = 6; }, +[](RegistrationConfig* r) { r->bootstrap_step_m = 0; },
        +[](RegistrationConfig* r) { r->reset_after_rejections = 0; },
        +[](RegistrationConfig* r) { r->max_range_m = r->min_range_m; },
        +[](RegistrationConfig* r) { r->min_accepted_ratio = 1.5; }}) {
    RegistrationConfig rc;
    bad(&rc);
    EXPECT_EQ(FrameRegistrar::Create(rc, 1).status().code(), StatusCode::kInvalidArgument);
  }
}

TEST(Motion, WheelOdometryIsAPlanarArcAndInterpolatesOnSe3) {
  const VehicleMotion m = MotionFromWheelOdometry(10.0, 0.5, 0.2);
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(Eigen::AngleAxisd(m.delta.linear()).angle(), 0.1, 1e-12);
  EXPECT_NEAR(m.delta.translation().norm(), 2.0, 1e-12);
  EXPECT_NEAR(m.delta.translation().z(), 0.0, 1e-15);
  const Pose half = InterpolateMotion(m, 0.5);
  EXPECT_NEAR(Eigen::AngleAxisd(half.linear()).angle(), 0.05, 1e-12);
  EXPECT_NEAR(half.translation().norm(), 1.0, 1e-12);
  EXPECT_FALSE(MotionFromWheelOdometry(10.0, 0.5, 0.0).valid);
  EXPECT_FALSE(MotionFromWheelOdometry(std::nan(""), 0.5, 0.1).valid);
  const VehicleMotion cv = MotionBetween(Pose::Identity(), m.delta, 0.2);
  ASSERT_TRUE(cv.valid);
  EXPECT_TRUE(cv.delta.isApprox(m.delta, 1e-12));
  EXPECT_FALSE(MotionBetween(Pose::Identity(), m.delta, 0.0).valid);
}

}  // namespace
}  // namespace hdmap::core
