// SyntheticSource: the pouring scene delivered as two live cameras.
#include "daemon/capture/synthetic_source.hpp"

#include <cstdint>
#include <thread>
#include <vector>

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
  EXPECT_EQ(sources[0]->name(), "synthetic:water_path:left");
  EXPECT_EQ(sources[0]->state(), SourceState::kStarting);
  struct Got {
    Side side;
    CapturedFrame frame;
  };
  std::vector<Got> got;
  for (int i = 0; i < 3; ++i) {
    for (const Side side : {Side::kLeft, Side::kRight}) {
      CapturedFrame f;
      ASSERT_TRUE(sources[int(side)]->next(f, kWait));
      got.push_back({side, {f.gray.clone(), f.t_ns, f.sequence}});
    }
  }
  EXPECT_EQ(sources[0]->state(), SourceState::kStreaming);
  // Compared after capture so that rendering the reference does not make the sources lag.
  PouringScene reference(pouring_scenario("water_path"), 7);
  // Every frame of either camera is stamped at one common origin plus the scene's own
  // capture time of that camera and frame: the scene's offset and jitter survive exactly,
  // and frames a loaded machine skipped only show as sequence gaps.
  const int64_t origin =
      got[0].frame.t_ns - reference.capture_time_ns(Side::kLeft, int64_t(got[0].frame.sequence));
  uint64_t last[2] = {0, 0};
  bool first[2] = {true, true};
  cv::Mat expected;
  for (const Got& g : got) {
    const auto seq = int64_t(g.frame.sequence);
    EXPECT_EQ(g.frame.t_ns - reference.capture_time_ns(g.side, seq), origin);
    if (!first[int(g.side)]) {
      EXPECT_GT(g.frame.sequence, last[int(g.side)]);
    }
    first[int(g.side)] = false;
    last[int(g.side)] = g.frame.sequence;
    // Each side's own scene instance renders what any instance with that seed renders.
    reference.render(g.side, seq, expected);
    EXPECT_EQ(cv::norm(g.frame.gray, expected, cv::NORM_INF), 0.0);
    EXPECT_EQ(g.frame.gray.size(), reference.calibration().image_size);
  }
  EXPECT_EQ(last[0] + 1 - 3, sources[0]->dropped());
  EXPECT_EQ(last[1] + 1 - 3, sources[1]->dropped());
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

TEST(SyntheticSource, RendersAtOnceUntilRenderTimesAreKnownThenTwiceTheLongestBeforeItIsDue) {
  EXPECT_EQ(SyntheticSource::render_start_ns(5'000'000'000, -1), INT64_MIN);
  EXPECT_EQ(SyntheticSource::render_start_ns(5'000'000'000, 2'000'000),
            5'000'000'000 - 4'000'000 - SyntheticSource::kRenderMarginNs);
}

// A camera's frame costs the host nothing until shortly before it is due: a call that gives up
// before then renders nothing (with render-ahead it rendered the next frame right after
// delivering one, so the simulated camera's work landed on the cores while the daemon processed
// that frame).
TEST(SyntheticSource, NothingIsRenderedBeforeTheNextFramesRenderTime) {
  SyntheticSource src(synthetic(), Side::kLeft, nullptr);
  CapturedFrame f;
  for (size_t i = 0; i <= SyntheticSource::kRenderWindow; ++i) ASSERT_TRUE(src.next(f, kWait));
  int checked = 0;
  for (int i = 0; i < 20; ++i) {
    const int64_t start = src.next_render_ns();
    ASSERT_GT(start, INT64_MIN) << "the render times are known";
    const uint64_t renders = src.renders();
    const bool got = src.next(f, std::chrono::milliseconds(0));
    if (start > monotonic_now_ns()) {  // the call ended before the render time
      EXPECT_FALSE(got);
      EXPECT_EQ(src.renders(), renders);
      ++checked;
    }
    if (!got) {
      ASSERT_TRUE(src.next(f, kWait));
    }
  }
  // Renders that take longer than a third of a frame (an instrumented build) start at once.
  if (checked == 0) GTEST_SKIP() << "every render was due at once here";
}

TEST(SyntheticSource, SlowMotionDelaysEachFrameByWholePeriodsAndKeepsFramesAndSkew) {
  SourceConfig c = synthetic();
  c.slow_motion = 3.0;
  auto sources = make_stereo_sources(c, c);
  PouringScene reference(pouring_scenario("water_path"), 7);
  const double period_ns = 1e9 / reference.fps();
  CapturedFrame f[2][2];
  for (int i = 0; i < 2; ++i)
    for (const Side side : {Side::kLeft, Side::kRight}) {
      ASSERT_TRUE(sources[int(side)]->next(f[int(side)][i], kWait));
      f[int(side)][i].gray = f[int(side)][i].gray.clone();
    }
  // Stamp = origin + the scene's real-time capture time + 2 extra periods per frame index, on
  // both cameras: the left/right offset and jitter are those of real time.
  const auto extra = [&](const CapturedFrame& g) {
    return std::llround(2.0 * period_ns * double(g.sequence));
  };
  const int64_t origin = f[0][0].t_ns -
                         reference.capture_time_ns(Side::kLeft, int64_t(f[0][0].sequence)) -
                         extra(f[0][0]);
  cv::Mat expected;
  for (const Side side : {Side::kLeft, Side::kRight})
    for (int i = 0; i < 2; ++i) {
      const CapturedFrame& g = f[int(side)][i];
      EXPECT_EQ(g.t_ns - reference.capture_time_ns(side, int64_t(g.sequence)) - extra(g), origin);
      reference.render(side, int64_t(g.sequence), expected);
      EXPECT_EQ(cv::norm(g.gray, expected, cv::NORM_INF), 0.0);
    }
  EXPECT_THROW(SyntheticSource(
                   [] {
                     SourceConfig w = synthetic("walking");
                     w.slow_motion = 2.0;
                     return w;
                   }(),
                   Side::kLeft, nullptr),
               InputError);
}

// right_offset_ms replaces the scene's seeded delay of the right camera (the camera phase).
TEST(SyntheticSource, RightOffsetSetsTheRightCamerasDelay) {
  SourceConfig c = synthetic();
  c.right_offset_ms = 3.25;
  auto sources = make_stereo_sources(c, c);
  PouringScene reference(pouring_scenario("water_path"), 7, 3'250'000);
  EXPECT_EQ(reference.right_offset_ns(), 3'250'000);
  CapturedFrame f[2];
  for (const Side side : {Side::kLeft, Side::kRight})
    ASSERT_TRUE(sources[int(side)]->next(f[int(side)], kWait));
  // Both stamps are the scene's capture times from one origin: the right one 3.25 ms (plus the
  // two cameras' jitter) after the left grid.
  const int64_t origin = f[0].t_ns - reference.capture_time_ns(Side::kLeft, int64_t(f[0].sequence));
  EXPECT_EQ(f[1].t_ns - reference.capture_time_ns(Side::kRight, int64_t(f[1].sequence)), origin);
  EXPECT_THROW(PouringScene(pouring_scenario("water_path", 1.0), 7, 17'000'000), InputError)
      << "beyond a frame";
  SourceConfig w = synthetic("walking");
  w.right_offset_ms = 1.0;
  EXPECT_THROW(SyntheticSource(w, Side::kLeft, nullptr), InputError);
}

TEST(SyntheticSource, UnknownScenarioIsAnInputError) {
  EXPECT_THROW(SyntheticSource(synthetic("no_such_scenario"), Side::kLeft, nullptr), InputError);
}

}  // namespace
}  // namespace stereoflow
