// SyntheticSource: the pouring scene delivered as two live cameras.
#include "daemon/capture/synthetic_source.hpp"

#include <thread>

#include <gtest/gtest.h>

#include "daemon/capture/make_source.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

SourceConfig synthetic(const std::string& scenario = "water_path", uint64_t seed = 7) {
  SourceConfig c;
  c.kind = SourceKind::kSynthetic;
  c.scenario = scenario;
  c.seed = seed;
  return c;
}

constexpr std::chrono::milliseconds kWait{500};

TEST(SyntheticSource, DeliversTheScenesFramesWithScheduledTimestampsAndSkew) {
  auto sources = make_stereo_sources(synthetic(), synthetic());
  PouringScene reference(pouring_scenario("water_path"), 7);
  EXPECT_EQ(sources[0]->name(), "synthetic:water_path:left");
  EXPECT_EQ(sources[0]->state(), SourceState::kStarting);
  CapturedFrame l, r;
  cv::Mat expected;
  for (int64_t i = 0; i < 3; ++i) {
    ASSERT_TRUE(sources[0]->next(l, kWait));
    ASSERT_TRUE(sources[1]->next(r, kWait));
    if (sources[0]->dropped() + sources[1]->dropped() > 0) GTEST_SKIP() << "machine too loaded to keep 60 FPS";
    EXPECT_EQ(l.sequence, uint64_t(i));
    EXPECT_EQ(r.sequence, uint64_t(i));
    // The two cameras keep the scene's own relative timing (offset + jitter) exactly.
    EXPECT_EQ(r.t_ns - l.t_ns, reference.capture_time_ns(Side::kRight, i) - reference.capture_time_ns(Side::kLeft, i));
    // Each side's own scene instance renders what any instance with that seed renders.
    reference.render(Side::kLeft, i, expected);
    EXPECT_EQ(cv::norm(l.gray, expected, cv::NORM_INF), 0.0);
    reference.render(Side::kRight, i, expected);
    EXPECT_EQ(cv::norm(r.gray, expected, cv::NORM_INF), 0.0);
  }
  EXPECT_EQ(l.gray.size(), reference.calibration().image_size);
  EXPECT_EQ(sources[0]->state(), SourceState::kStreaming);
}

TEST(SyntheticSource, SlowConsumerLosesTheOldestFramesAndTheyAreCounted) {
  SyntheticSource src(synthetic(), Side::kLeft, nullptr);
  CapturedFrame f;
  ASSERT_TRUE(src.next(f, kWait));
  // 200 ms is 12 frame periods: more than the kMaxLagFrames a camera would buffer.
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  ASSERT_TRUE(src.next(f, kWait));
  EXPECT_GE(src.dropped(), 1u);
  EXPECT_EQ(f.sequence, src.dropped() + 1) << "sequence gaps equal the frames dropped";
}

TEST(SyntheticSource, UnknownScenarioIsAnInputError) {
  EXPECT_THROW(SyntheticSource(synthetic("no_such_scenario"), Side::kLeft, nullptr), InputError);
}

}  // namespace
}  // namespace stereoflow
