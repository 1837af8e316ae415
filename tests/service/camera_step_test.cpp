#include "daemon/service/camera_step.hpp"

#include <algorithm>
#include <vector>

#include <gtest/gtest.h>

#include "daemon/core/stereo_pairer.hpp"

namespace stereoflow {
namespace {

using namespace std::chrono_literals;
constexpr int L = CameraStep::kLeft, R = CameraStep::kRight;
constexpr int64_t kMs = 1'000'000;
constexpr int64_t kSkew = 12'500'000;  // pairing.max_skew_ms default

void push(FrameQueue& q, int64_t t_ns) {
  CapturedFrame f;
  f.gray = cv::Mat(2, 2, CV_8UC1, cv::Scalar(0));
  f.t_ns = t_ns;
  f.sequence = static_cast<uint64_t>(t_ns / kMs + 1000);
  q.push(f);
}

TEST(FrameQueue, PopFrontIfDropsAndCountsTheSkippedFramesAndKeepsWhatItDoesNotTake) {
  using P = FrameQueue::FrontPop;
  FrameQueue q(4);
  for (int64_t t : {-30, -14, 3, 19}) push(q, t * kMs);
  EXPECT_EQ(q.pending(), 4u);
  const auto before_zero = [](int64_t t) { return t < 0; };
  CapturedFrame out;
  EXPECT_EQ(q.pop_front_if(
                before_zero, [](int64_t) { return false; }, out),
            P::kKept);
  EXPECT_EQ(q.dropped(), 2u);
  EXPECT_EQ(q.pending(), 2u);
  int64_t front = 0;
  ASSERT_TRUE(q.front_time(front));
  EXPECT_EQ(front, 3 * kMs);
  EXPECT_EQ(q.pop_front_if(
                before_zero, [](int64_t) { return true; }, out),
            P::kTaken);
  EXPECT_EQ(out.t_ns, 3 * kMs);
  EXPECT_EQ(q.pending(), 1u);
  EXPECT_EQ(q.pop_front_if([](int64_t) { return true; }, [](int64_t) { return true; }, out),
            P::kEmpty);
  EXPECT_EQ(q.dropped(), 3u);    // all skipped: none taken
  EXPECT_EQ(out.t_ns, 3 * kMs);  // untouched
  EXPECT_FALSE(q.front_time(front));
}

TEST(CameraStep, UnpairableIsARightFrameNoLeftFrameCanPairWith) {
  const int64_t left[] = {0, 100 * kMs, 200 * kMs};
  EXPECT_FALSE(CameraStep::unpairable(50 * kMs, left, 0, true, kSkew));  // no left frame taken yet
  // Near a taken left frame: it pairs.
  EXPECT_FALSE(CameraStep::unpairable(112 * kMs, left, 3, true, kSkew));
  EXPECT_FALSE(CameraStep::unpairable(-12 * kMs, left, 3, true, kSkew));
  // Between taken left frames, beyond max_skew of each: the left frames that could pair with
  // it were dropped, and later ones are newer than the newest.
  EXPECT_TRUE(CameraStep::unpairable(50 * kMs, left, 3, true, kSkew));
  EXPECT_TRUE(CameraStep::unpairable(187 * kMs, left, 3, false, kSkew));
  // From newest - max_skew on, a left frame still to come may pair with it.
  EXPECT_FALSE(CameraStep::unpairable(188 * kMs, left, 3, true, kSkew));
  EXPECT_FALSE(CameraStep::unpairable(500 * kMs, left, 3, true, kSkew));
  // Older than the oldest remembered left frame: unpairable if those are all the left took,
  // not judged if older ones were forgotten.
  EXPECT_TRUE(CameraStep::unpairable(-13 * kMs, left, 3, true, kSkew));
  EXPECT_FALSE(CameraStep::unpairable(-13 * kMs, left, 3, false, kSkew));
}

// Both behind (a frame waiting when each comes): the right takes the frame pairing with the
// left's, not its own oldest, and the older ones are dropped and counted.
TEST(CameraStep, WhenBothAreBehindTheRightTakesTheFramePairingWithTheLefts) {
  FrameQueue ql(4), qr(4);
  for (int64_t t : {-17, 0, 17, 33, 50}) push(ql, t * kMs);
  for (int64_t t : {-47, -30, -14, 3, 19}) push(qr, t * kMs);
  CameraStep step;
  CapturedFrame l, r;
  ASSERT_TRUE(step.take(L, ql, l, 0ms, kSkew));
  EXPECT_EQ(l.t_ns, 0);
  ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));
  EXPECT_EQ(r.t_ns, 3 * kMs);
  EXPECT_EQ(qr.dropped(), 3u);  // -47 by the full queue, -30 and -14 as unpairable
  EXPECT_EQ(step.unpairable_dropped(), 2u);
  EXPECT_EQ(step.followed(), 1u);
}

// A right frame whose left frame was taken earlier (the left kept up, the right has a backlog)
// is not dropped: the pairer still waits for it.
TEST(CameraStep, ABehindRightKeepsTheFramesOfLeftFramesAlreadyTaken) {
  FrameQueue ql(4), qr(4);
  CameraStep step;
  CapturedFrame l, r;
  for (int64_t t : {0, 17, 33}) {
    push(ql, t * kMs);
    ASSERT_TRUE(step.take(L, ql, l, 0ms, kSkew));  // nothing waiting: keeping up
  }
  for (int64_t t : {5, 22, 38, 55}) push(qr, t * kMs);
  push(ql, 50 * kMs);
  push(ql, 67 * kMs);
  ASSERT_TRUE(step.take(L, ql, l, 0ms, kSkew));  // behind now, the right idle: no wait
  EXPECT_EQ(l.t_ns, 50 * kMs);
  for (int64_t t : {5, 22, 38, 55}) {
    ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));
    EXPECT_EQ(r.t_ns, t * kMs);
  }
  EXPECT_EQ(qr.dropped(), 0u);
  EXPECT_EQ(step.unpairable_dropped(), 0u);
}

// The round: a behind left does not take while a behind right processes; a behind right that
// comes back while the left is about to take waits for the left's frame and then follows it.
// (Timeouts of 0: each false return is where a flow thread would wait.)
TEST(CameraStep, BehindSidesTakeTheirFramesInRounds) {
  FrameQueue ql(4), qr(4);
  for (int64_t t : {0, 17, 33}) push(ql, t * kMs);
  for (int64_t t : {-30, 5, 22}) push(qr, t * kMs);
  CameraStep step;
  CapturedFrame l, r;
  ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));  // behind; the left is idle: no wait
  EXPECT_EQ(r.t_ns, -30 * kMs);
  // Behind, and the right processes a frame it took behind, short of this frame's time.
  EXPECT_FALSE(step.take(L, ql, l, 0ms, kSkew));
  EXPECT_EQ(ql.pending(), 3u);
  for (int64_t t : {39, 55}) push(qr, t * kMs);  // 4 waiting: 5, 22, 39, 55
  // The right is done and comes back: the left is about to take, and its frames are newer
  // than every left frame taken (none), so it waits for the left's.
  EXPECT_FALSE(step.take(R, qr, r, 0ms, kSkew));
  EXPECT_EQ(qr.pending(), 4u);
  ASSERT_TRUE(step.take(L, ql, l, 0ms, kSkew));  // the right no longer processes
  EXPECT_EQ(l.t_ns, 0);
  ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));
  EXPECT_EQ(r.t_ns, 5 * kMs);  // pairs with 0
  EXPECT_EQ(step.followed(), 1u);
  // Next round, the right done first: its next frame (22) is beyond max_skew of the left's
  // newest (0), so it waits while the left processes its in-step frame.
  EXPECT_FALSE(step.take(R, qr, r, 0ms, kSkew));
  ASSERT_TRUE(step.take(L, ql, l, 0ms, kSkew));  // the right is not processing: no wait
  EXPECT_EQ(l.t_ns, 17 * kMs);
  ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));
  EXPECT_EQ(r.t_ns, 22 * kMs);
  EXPECT_EQ(step.followed(), 2u);
  // A behind left whose partner the right already took (22 for 17, and 33 is within
  // max_skew of 22) does not wait for the right.
  push(ql, 50 * kMs);
  ASSERT_TRUE(step.take(L, ql, l, 0ms, kSkew));
  EXPECT_EQ(l.t_ns, 33 * kMs);
  EXPECT_EQ(qr.dropped(), 0u);
}

// A side that keeps up (nothing waiting when it comes) waits for its camera only, so it never
// holds the other back, nor does a side that is idle or down. (Timeouts of 0, as above.)
TEST(CameraStep, ASideThatKeepsUpIsNeverHeldBack) {
  FrameQueue ql(4), qr(4);
  CameraStep step;
  CapturedFrame l, r;
  for (int64_t t : {5, 35}) push(qr, t * kMs);
  ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));  // behind, processing from here on
  EXPECT_EQ(r.t_ns, 5 * kMs);
  // The left's queue is empty: it waits for its camera, not for the right, and does not
  // count as about to take.
  EXPECT_FALSE(step.take(L, ql, l, 0ms, kSkew));
  ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));  // behind (35 waiting): no left frame to wait for
  EXPECT_EQ(r.t_ns, 35 * kMs);
  EXPECT_EQ(step.followed(), 0u);
  // The left camera delivers; the right already took this frame's partner (35 for 40), so
  // the left does not wait for the right to come back.
  push(ql, 40 * kMs);
  ASSERT_TRUE(step.take(L, ql, l, 0ms, kSkew));
  EXPECT_EQ(l.t_ns, 40 * kMs);
  // A left camera that is down: the left thread finds nothing and the right is not held.
  EXPECT_FALSE(step.take(L, ql, l, 0ms, kSkew));
  push(qr, 52 * kMs);
  push(qr, 69 * kMs);
  ASSERT_TRUE(step.take(R, qr, r, 0ms, kSkew));
  EXPECT_EQ(r.t_ns, 52 * kMs);
  EXPECT_EQ(qr.dropped(), 0u);
}

// A deterministic simulation of two flow threads on virtual time (0.5 ms ticks): 60 FPS
// cameras, the right 5 ms after the left, queues of 4, and a flow stage that takes `proc_ms`
// per frame. A side whose take() returns false tries again at the next tick (as a flow thread
// waits). The processed frames are paired as the daemon pairs them (StereoPairer).
struct SimResult {
  std::vector<int64_t> taken[2];
  uint64_t pairs = 0, queue_drops[2] = {0, 0};
};

// `burst_ms` > 0: each capture thread delivers only every burst_ms (phases differ per side),
// the frames due since its last delivery at once, as a starved capture thread does.
SimResult simulate(bool gate, int proc_ms_left, int proc_ms_right, int burst_ms = 0,
                   int seconds = 10) {
  constexpr int64_t kTick = 500'000, kPeriod = 16'666'667, kOffset = 5 * kMs;
  FrameQueue q[2] = {FrameQueue(4), FrameQueue(4)};
  CameraStep step;
  SimResult out;
  int64_t next_frame[2] = {0, 0}, busy_until[2] = {0, 0};
  bool came_idle[2] = {false, false};  // came back to an empty queue (again would change nothing)
  const int64_t proc[2] = {proc_ms_left * kMs, proc_ms_right * kMs};
  CapturedFrame f;
  for (int64_t now = 0; now < seconds * 1'000'000'000LL; now += kTick) {
    for (int s = 0; s < 2; ++s) {
      const int64_t phase = s * 17 * kMs;
      const bool delivers = burst_ms == 0 || (now - phase) % (burst_ms * kMs) < kTick;
      while (delivers && next_frame[s] * kPeriod + s * kOffset <= now)
        push(q[s], next_frame[s]++ * kPeriod + s * kOffset);
    }
    for (int s = 0; s < 2; ++s) {
      if (now < busy_until[s]) continue;
      if (q[s].pending() == 0 && came_idle[s]) continue;
      came_idle[s] = q[s].pending() == 0;
      const bool got = gate ? step.take(s, q[s], f, 0ms, kSkew) : q[s].pop(f, 0ms);
      if (!got) continue;
      out.taken[s].push_back(f.t_ns);
      busy_until[s] = now + proc[s];
    }
  }
  for (int s = 0; s < 2; ++s) out.queue_drops[s] = q[s].dropped();
  // Pair in time order, as the stereo thread receives them.
  StereoPairer pairer(StereoPairer::Params{kSkew});
  size_t i[2] = {0, 0};
  StereoPairer::Pair p;
  while (i[0] < out.taken[0].size() || i[1] < out.taken[1].size()) {
    const bool left = i[1] >= out.taken[1].size() ||
                      (i[0] < out.taken[0].size() && out.taken[0][i[0]] <= out.taken[1][i[1]]);
    const int s = left ? 0 : 1;
    const StereoPairer::Entry e{out.taken[s][i[s]], static_cast<int>(i[s] % 1000)};
    if (left)
      pairer.push_left(e);
    else
      pairer.push_right(e);
    ++i[s];
    while (pairer.pop(p)) out.pairs += p.paired();
  }
  pairer.finish();
  while (pairer.pop(p)) out.pairs += p.paired();
  return out;
}

uint64_t fewer(const SimResult& r) { return std::min(r.taken[0].size(), r.taken[1].size()); }

// Both far behind (100 and 80 ms a frame against 16.7 ms: the queues overflow). Without the
// gate few processed frames pair; in step nearly every one does.
TEST(CameraStep, SimulatedOverloadPairsTheFramesProcessed) {
  for (const auto& [left_ms, right_ms] : {std::pair{100, 80}, std::pair{80, 100}}) {
    SCOPED_TRACE(testing::Message() << "flow stage " << left_ms << " / " << right_ms << " ms");
    const SimResult before = simulate(false, left_ms, right_ms);
    const SimResult after = simulate(true, left_ms, right_ms);
    std::printf(
        "%d/%d ms: no gate: left %zu right %zu pairs %llu; in step: left %zu right %zu pairs "
        "%llu\n",
        left_ms, right_ms, before.taken[0].size(), before.taken[1].size(),
        static_cast<unsigned long long>(before.pairs), after.taken[0].size(), after.taken[1].size(),
        static_cast<unsigned long long>(after.pairs));
    const uint64_t slower = 10'000 / std::max(left_ms, right_ms);  // frames the slower side can do
    ASSERT_GE(fewer(before), slower - 1);
    EXPECT_LE(static_cast<double>(before.pairs),
              0.6 * static_cast<double>(fewer(before)));  // the collapse
    ASSERT_GE(fewer(after), slower - 1);                  // the slower side's rate is kept
    EXPECT_GE(static_cast<double>(after.pairs), 0.95 * static_cast<double>(fewer(after)));
    EXPECT_GT(after.queue_drops[0], 0u);
    EXPECT_GT(after.queue_drops[1], 0u);
  }
}

// The same with starved capture threads that deliver in bursts every 50 ms: the queues do not
// necessarily drop, but the flow threads find frames waiting, so they are behind all the same.
TEST(CameraStep, SimulatedOverloadWithBurstyCapturePairsTheFramesProcessed) {
  const SimResult before = simulate(false, 100, 80, 50);
  const SimResult after = simulate(true, 100, 80, 50);
  std::printf("no gate: left %zu right %zu pairs %llu; in step: left %zu right %zu pairs %llu\n",
              before.taken[0].size(), before.taken[1].size(),
              static_cast<unsigned long long>(before.pairs), after.taken[0].size(),
              after.taken[1].size(), static_cast<unsigned long long>(after.pairs));
  EXPECT_LT(static_cast<double>(before.pairs), 0.5 * static_cast<double>(fewer(before)));
  ASSERT_GE(fewer(after), 90u);
  EXPECT_GE(static_cast<double>(after.pairs), 0.95 * static_cast<double>(fewer(after)));
}

// Flow threads that keep up (5 ms a frame): the gate changes nothing, every frame is
// processed, in order, and pairs.
TEST(CameraStep, SimulatedKeepingUpTakesEveryFrameAsWithoutTheGate) {
  const SimResult before = simulate(false, 5, 5);
  const SimResult after = simulate(true, 5, 5);
  EXPECT_EQ(after.taken[0], before.taken[0]);
  EXPECT_EQ(after.taken[1], before.taken[1]);
  EXPECT_EQ(after.queue_drops[0] + after.queue_drops[1], 0u);
  EXPECT_GE(after.taken[0].size(), 599u);
  EXPECT_GE(after.pairs + 1, after.taken[0].size());  // the last left frame may lack its right
}

}  // namespace
}  // namespace stereoflow
