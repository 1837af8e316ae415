#include "daemon/core/stereo_pairer.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

constexpr int64_t kFrame = 16'666'667;  // 60 FPS

TEST(StereoPairer, PairsEachLeftWithNearestRight) {
  StereoPairer p;
  // Right camera 6 ms behind the left one.
  std::vector<StereoPairer::Pair> pairs;
  StereoPairer::Pair out;
  for (int i = 0; i < 10; ++i) {
    p.push_left({i * kFrame, i});
    while (p.pop(out)) pairs.push_back(out);
    p.push_right({i * kFrame + 6'000'000, 100 + i});
    while (p.pop(out)) pairs.push_back(out);
  }
  p.finish();
  while (p.pop(out)) pairs.push_back(out);
  ASSERT_EQ(pairs.size(), 10u);
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(pairs[i].left.handle, i);
    ASSERT_TRUE(pairs[i].paired());
    EXPECT_EQ(pairs[i].right.handle, 100 + i);
    EXPECT_EQ(pairs[i].skew_ns, 6'000'000);
  }
}

TEST(StereoPairer, WaitsUntilTheNearestIsKnown) {
  StereoPairer p;
  StereoPairer::Pair out;
  p.push_right({0, 0});
  p.push_left({10'000'000, 1});
  EXPECT_FALSE(p.pop(out)) << "a right frame after the left one may still be nearer";
  p.push_right({kFrame, 1});  // 6.7 ms after vs 10 ms before: the later one wins
  ASSERT_TRUE(p.pop(out));
  EXPECT_EQ(out.right.handle, 1);
  EXPECT_EQ(out.skew_ns, kFrame - 10'000'000);
}

// Feeds two time series in capture order (a right frame and a left frame at the same time: the
// right first) and records, for each left frame, the pair and the time of the newer of the two
// frames pushed last when it was decided: that is when a live daemon could publish it.
struct Fed {
  std::vector<StereoPairer::Pair> pairs;
  std::vector<int64_t> decided_at;  // capture time of the frame whose push let it be decided
};
Fed feed_in_time_order(StereoPairer& p, const std::vector<int64_t>& tl,
                       const std::vector<int64_t>& tr) {
  Fed f;
  StereoPairer::Pair out;
  size_t il = 0, ir = 0;
  while (il < tl.size() || ir < tr.size()) {
    int64_t now = 0;
    if (ir < tr.size() && (il == tl.size() || tr[ir] <= tl[il])) {
      now = tr[ir];
      p.push_right({tr[ir], static_cast<int>(ir)});
      ++ir;
    } else {
      now = tl[il];
      p.push_left({tl[il], static_cast<int>(il)});
      ++il;
    }
    while (p.pop(out)) {
      f.pairs.push_back(out);
      f.decided_at.push_back(now);
    }
  }
  p.finish();
  while (p.pop(out)) {
    f.pairs.push_back(out);
    f.decided_at.push_back(INT64_MAX);
  }
  return f;
}

// The nearest right frame by brute force over the whole series (ties: the earlier one).
int nearest(const std::vector<int64_t>& tr, int64_t t) {
  int best = -1;
  for (size_t j = 0; j < tr.size(); ++j)
    if (best < 0 || std::llabs(tr[j] - t) < std::llabs(tr[static_cast<size_t>(best)] - t))
      best = static_cast<int>(j);
  return best;
}

// Regular cameras, the right one 1..8 ms before the left: the nearest right frame is the one
// just before, and once the right camera's interval is known the pair is decided when the left
// frame comes, not a frame later when the next right frame proves it.
TEST(StereoPairer, DecidesAtOnceWhenTheNextRightFrameCannotBeNearer) {
  for (const int64_t lead_ns : {1'000'000LL, 4'000'000LL, 8'000'000LL}) {
    std::vector<int64_t> tl, tr;
    for (int i = 0; i < 40; ++i) {
      tl.push_back(i * kFrame);
      tr.push_back(i * kFrame - lead_ns);
    }
    StereoPairer p;
    const Fed f = feed_in_time_order(p, tl, tr);
    ASSERT_EQ(f.pairs.size(), tl.size());
    for (size_t i = 0; i < tl.size(); ++i) {
      ASSERT_EQ(f.pairs[i].left.handle, static_cast<int>(i));
      EXPECT_EQ(f.pairs[i].right.handle, static_cast<int>(i))
          << "lead " << lead_ns << " left " << i;
      // The right camera's interval is known from its kMinIntervals-th interval on.
      if (i > StereoPairer::kMinIntervals) {
        EXPECT_EQ(f.decided_at[i], tl[i])
            << "lead " << lead_ns << ": left " << i << " waited for the next right frame";
      }
    }
  }
}

// An irregular right camera, intervals alternating 12.67 / 20.67 ms (its jitter bound is then
// more than a quarter of its interval), 8 ms before the left: the pairer keeps the strict rule,
// waits for the next right frame (6.7 or 10.7 ms after the left one) and takes the nearest.
TEST(StereoPairer, IrregularCameraWaitsWhenTheNextRightFrameMayStillBeNearer) {
  std::vector<int64_t> tl, tr;
  const int64_t lead_ns = 8'000'000;
  for (int i = 0; i < 40; ++i) {
    tl.push_back(i * kFrame);
    tr.push_back(i * kFrame - lead_ns + (i % 2 ? 2'000'000 : -2'000'000));
  }
  StereoPairer p;
  const Fed f = feed_in_time_order(p, tl, tr);
  ASSERT_EQ(f.pairs.size(), tl.size());
  for (size_t i = 0; i + 1 < tl.size(); ++i) {
    EXPECT_EQ(f.pairs[i].right.handle, static_cast<int>(i));
    EXPECT_EQ(f.decided_at[i], tr[i + 1]);
  }
}

// Camera clocks with jitter (Gaussian, 0.5 ms per frame as the synthetic scene's; the pairer's
// jitter bound is then about 3 ms), dropped right frames and a burst (two right frames 2 ms
// apart), over 16 phases of the right camera spread over a frame: every pair is the nearest
// right frame or one at most the jitter bound (< 4 ms here) farther, and it is decided as soon
// as its later frame is here: the left frame when it goes with the right frame before it, the
// right frame when the left goes with it. The exceptions: the first kMinIntervals right frames
// (the interval is not known yet), a dropped right frame (the frame after the gap is too far,
// the pairer waited for it and takes the one before), the burst's second frame, nearer than any
// interval seen, which may come after the left frame was paired with the one before it, and the
// frames while the burst's intervals make the camera irregular (the strict rule then waits).
TEST(StereoPairer, EveryPhaseIsDecidedAtOnceWithinTheJitterBound) {
  std::mt19937_64 rng(7);
  std::normal_distribution<double> jitter(0.0, 0.5e6);
  for (int phase = 0; phase < 16; ++phase) {
    const int64_t offset = phase * kFrame / 16;
    std::vector<int64_t> tl, tr;
    int drops = 0;
    for (int i = 0; i < 400; ++i) {
      tl.push_back(i * kFrame + std::llround(std::clamp(jitter(rng), -2e6, 2e6)));
      if (i % 37 == 5) {  // dropped
        ++drops;
        continue;
      }
      tr.push_back(i * kFrame + offset + std::llround(std::clamp(jitter(rng), -2e6, 2e6)));
      if (i == 200) tr.push_back(tr.back() + 2'000'000);  // a burst
    }
    const auto burst_at = std::adjacent_find(
        tr.begin(), tr.end(), [](int64_t a, int64_t b) { return b - a == 2'000'000; });
    const int burst = static_cast<int>(burst_at - tr.begin()) + 1;
    int missed_burst = 0, waited = 0, nearest_taken = 0;
    StereoPairer p;
    const Fed f = feed_in_time_order(p, tl, tr);
    ASSERT_EQ(f.pairs.size(), tl.size());
    for (size_t i = 0; i < tl.size(); ++i) {
      const int want = nearest(tr, tl[i]);
      const int64_t want_d = std::llabs(tr[static_cast<size_t>(want)] - tl[i]);
      const bool close = want_d <= StereoPairer::Params{}.max_skew_ns;
      const StereoPairer::Pair& got = f.pairs[i];
      ASSERT_EQ(got.paired(), close) << "phase " << phase << " left " << i;
      if (!got.paired()) continue;
      if (want == burst && got.right.handle == burst - 1 && missed_burst++ == 0) continue;
      ASSERT_LT(std::llabs(got.skew_ns), want_d + 4'000'000) << "phase " << phase << " left " << i;
      ASSERT_LE(std::abs(got.right.handle - want), 1) << "phase " << phase << " left " << i;
      nearest_taken += got.right.handle == want;
      const int64_t later = std::max(tl[i], tr[static_cast<size_t>(got.right.handle)]);
      waited += f.decided_at[i] != later;
    }
    // Warm-up, one left frame per drop, and the burst's two short intervals, which make the
    // camera irregular while they are among the last kIntervalHistory.
    const int allowed =
        static_cast<int>(StereoPairer::kMinIntervals + StereoPairer::kIntervalHistory) + 2 + drops;
    EXPECT_LE(waited, allowed) << "phase " << phase;
    EXPECT_GT(nearest_taken, static_cast<int>(tl.size()) * 8 / 10) << "phase " << phase;
  }
}

TEST(StereoPairer, OrderOfArrivalDoesNotChangeTheResult) {
  // The same two time series, fed with rights far ahead vs far behind, pair identically.
  std::vector<int64_t> tl, tr;
  for (int i = 0; i < 30; ++i) {
    tl.push_back(i * kFrame + (i % 3) * 400'000);
    tr.push_back(i * kFrame + 9'000'000 + (i % 5) * 300'000);
  }
  auto run = [&](bool rights_first) {
    StereoPairer p;
    std::vector<int> got;
    StereoPairer::Pair out;
    auto drain = [&] {
      while (p.pop(out)) got.push_back(out.paired() ? out.right.handle : -1);
    };
    if (rights_first) {
      for (int i = 0; i < 12; ++i) p.push_right({tr[i], i});
      for (int i = 0; i < 30; ++i) {
        p.push_left({tl[i], i});
        drain();
        if (i + 12 < 30) p.push_right({tr[i + 12], i + 12});
        drain();
      }
    } else {
      for (int i = 0; i < 30; ++i) {
        p.push_left({tl[i], i});
        drain();
        p.push_right({tr[i], i});
        drain();
      }
    }
    p.finish();
    drain();
    return got;
  };
  EXPECT_EQ(run(true), run(false));
}

TEST(StereoPairer, TooFarApartIsUnpaired) {
  StereoPairer p({.max_skew_ns = 5'000'000});
  StereoPairer::Pair out;
  p.push_left({0, 0});
  p.push_right({8'000'000, 0});
  ASSERT_TRUE(p.pop(out));
  EXPECT_FALSE(out.paired());
}

TEST(StereoPairer, ExpireDecidesWhenTheOtherCameraIsSilent) {
  StereoPairer p;
  StereoPairer::Pair out;
  p.push_right({0, 7});
  p.push_left({2'000'000, 0});
  EXPECT_FALSE(p.pop(out));
  p.expire(2'000'000 + 50'000'000, 40'000'000);
  ASSERT_TRUE(p.pop(out));
  EXPECT_EQ(out.right.handle, 7);
}

TEST(StereoPairer, FullLeftQueueDropsOldestAndCounts) {
  StereoPairer p;
  for (int i = 0; i < static_cast<int>(StereoPairer::kCapacity) + 3; ++i)
    p.push_left({i * kFrame, i});
  EXPECT_EQ(p.dropped_left(), 3u);
  p.finish();
  StereoPairer::Pair out;
  ASSERT_TRUE(p.pop(out));
  EXPECT_EQ(out.left.handle, 3);
}

TEST(StereoPairer, FollowsRecordedDecisionsInsteadOfTheTimes) {
  // What a loaded daemon did: the left frame at 10 ms was expired with the right frame at 0
  // (the one at 16.7 ms, nearer, came too late); the left frame at 2 frames went unpaired.
  StereoPairer p;
  p.follow({{10'000'000, 0}, {2 * kFrame + 10'000'000, StereoPairer::kUnpaired}});
  StereoPairer::Pair out;
  p.push_right({0, 0});
  p.push_left({10'000'000, 1});
  ASSERT_TRUE(p.pop(out)) << "the recorded right frame is here: no need to wait";
  ASSERT_TRUE(out.paired());
  EXPECT_EQ(out.right.handle, 0);
  EXPECT_EQ(out.skew_ns, -10'000'000);
  p.push_right({kFrame, 1});
  p.push_left({kFrame + 10'000'000, 2});  // no decision recorded: paired by time
  p.push_right({2 * kFrame, 2});
  ASSERT_TRUE(p.pop(out));
  EXPECT_EQ(out.left.handle, 2);
  EXPECT_EQ(out.right.handle, 2);  // 6.7 ms after beats 10 ms before
  p.push_left({2 * kFrame + 10'000'000, 3});
  ASSERT_TRUE(p.pop(out)) << "recorded unpaired: decided at once";
  EXPECT_EQ(out.left.handle, 3);
  EXPECT_FALSE(out.paired());
}

TEST(StereoPairer, FollowFallsBackToTimesWhenTheRecordedRightFrameIsMissing) {
  StereoPairer p;
  p.follow({{10'000'000, 5'000'000}});  // that right frame is not in this stream
  StereoPairer::Pair out;
  p.push_right({0, 0});
  p.push_left({10'000'000, 1});
  EXPECT_FALSE(p.pop(out)) << "the recorded right frame may still come";
  p.push_right({kFrame, 1});  // later than the recorded one: it will not come
  ASSERT_TRUE(p.pop(out));
  ASSERT_TRUE(out.paired());
  EXPECT_EQ(out.right.handle, 1);
}

}  // namespace
}  // namespace stereoflow
