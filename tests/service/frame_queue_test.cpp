#include "daemon/service/frame_queue.hpp"

#include <set>
#include <thread>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

using namespace std::chrono_literals;

CapturedFrame frame(uint64_t seq) {
  CapturedFrame f;
  f.gray = cv::Mat(4, 6, CV_8UC1, cv::Scalar(static_cast<double>(seq % 256)));
  f.t_ns = static_cast<int64_t>(seq) * 1000;
  f.sequence = seq;
  return f;
}

TEST(FrameQueue, DropsTheOldestWhenFullAndCountsIt) {
  FrameQueue q(3);
  for (uint64_t i = 1; i <= 5; ++i) q.push(frame(i), static_cast<int64_t>(i) * 7);
  EXPECT_EQ(q.dropped(), 2u);
  CapturedFrame out;
  int64_t arrival = 0;
  for (uint64_t expect = 3; expect <= 5; ++expect) {
    ASSERT_TRUE(q.pop(out, 0ms, &arrival));
    EXPECT_EQ(out.sequence, expect);
    EXPECT_EQ(out.t_ns, static_cast<int64_t>(expect) * 1000);
    EXPECT_EQ(arrival, static_cast<int64_t>(expect) * 7);
    EXPECT_EQ(out.gray.at<uint8_t>(2, 3), expect);
  }
  EXPECT_FALSE(q.pop(out, 0ms));
}

TEST(FrameQueue, PushCopiesSoTheSourceMayReuseItsBuffer) {
  FrameQueue q(2);
  CapturedFrame f = frame(1);
  q.push(f);
  f.gray.setTo(99);  // the source overwrites its buffer for the next frame
  CapturedFrame out;
  ASSERT_TRUE(q.pop(out, 0ms));
  EXPECT_EQ(out.gray.at<uint8_t>(0, 0), 1);
}

TEST(FrameQueue, BuffersCirculateWithoutNewAllocations) {
  FrameQueue q(2);
  CapturedFrame out;
  std::set<const uint8_t*> buffers;
  for (uint64_t i = 0; i < 50; ++i) {
    q.push(frame(i));
    ASSERT_TRUE(q.pop(out, 0ms));
    buffers.insert(out.gray.data);
  }
  // Two slots plus the consumer's own buffer: nothing beyond them is ever allocated.
  EXPECT_LE(buffers.size(), 3u);
}

TEST(FrameQueue, CloseWakesAWaitingConsumer) {
  FrameQueue q(2);
  std::thread t([&] {
    std::this_thread::sleep_for(20ms);
    q.close();
  });
  CapturedFrame out;
  EXPECT_FALSE(q.pop(out, 10s));
  t.join();
}

}  // namespace
}  // namespace stereoflow
