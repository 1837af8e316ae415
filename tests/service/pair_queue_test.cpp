// PairQueue: the stereo thread -> depth-flow thread hand-over never blocks and drops the oldest.
#include "daemon/service/pair_queue.hpp"

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

RectifiedPair meta(int64_t t) {
  RectifiedPair m;
  m.t_left_ns = t;
  m.t_right_ns = t + 1;
  m.left_sequence = static_cast<uint64_t>(t);
  return m;
}

TEST(PairQueue, FullQueueDropsTheOldestAndCountsIt) {
  PairQueue q(2);
  const cv::Mat a(4, 6, CV_8UC1, cv::Scalar(1)), b(4, 6, CV_8UC1, cv::Scalar(2));
  EXPECT_TRUE(q.push(a, b, meta(10)));
  EXPECT_TRUE(q.push(a, b, meta(20)));
  EXPECT_FALSE(q.push(b, a, meta(30)));  // 10 dropped
  EXPECT_EQ(q.dropped(), 1u);
  RectifiedPair out;
  ASSERT_TRUE(q.pop(out, std::chrono::milliseconds(0)));
  EXPECT_EQ(out.t_left_ns, 20);
  ASSERT_TRUE(q.pop(out, std::chrono::milliseconds(0)));
  EXPECT_EQ(out.t_left_ns, 30);
  EXPECT_EQ(out.t_right_ns, 31);
  EXPECT_EQ(out.left.at<uint8_t>(0, 0), 2);  // copied, not shared
  EXPECT_EQ(out.right.at<uint8_t>(0, 0), 1);
  EXPECT_FALSE(q.pop(out, std::chrono::milliseconds(1)));
}

TEST(PairQueue, CopiesSoTheProducerMayReuseItsBuffers) {
  PairQueue q(1);
  cv::Mat a(4, 6, CV_8UC1, cv::Scalar(7));
  q.push(a, a, meta(1));
  a.setTo(9);
  RectifiedPair out;
  ASSERT_TRUE(q.pop(out, std::chrono::milliseconds(0)));
  EXPECT_EQ(out.left.at<uint8_t>(0, 0), 7);
}

TEST(PairQueue, CloseWakesTheConsumer) {
  PairQueue q(2);
  q.close();
  RectifiedPair out;
  EXPECT_FALSE(q.pop(out, std::chrono::milliseconds(1000)));
}

}  // namespace
}  // namespace stereoflow
