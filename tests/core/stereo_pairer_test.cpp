#include "daemon/core/stereo_pairer.hpp"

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
  for (int i = 0; i < static_cast<int>(StereoPairer::kCapacity) + 3; ++i) p.push_left({i * kFrame, i});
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
