#include "daemon/service/stats.hpp"
#include "daemon/capture/start_clock.hpp"

#include <vector>

#include <gtest/gtest.h>

namespace stereoflow {
namespace {

TEST(Percentile, NearestRank) {
  std::vector<double> v;
  for (int i = 100; i >= 1; --i) v.push_back(i);  // 1..100, reversed
  EXPECT_DOUBLE_EQ(percentile(v.data(), v.size(), 0.50), 50);
  EXPECT_DOUBLE_EQ(percentile(v.data(), v.size(), 0.99), 99);
  EXPECT_DOUBLE_EQ(percentile(v.data(), v.size(), 1.0), 100);
  EXPECT_DOUBLE_EQ(percentile(v.data(), 0, 0.5), 0);
}

TEST(LatencyWindow, TakeSummarizesAndStartsANewWindow) {
  LatencyWindow w;
  for (int i = 1; i <= 200; ++i) w.add(i * 0.1);
  const LatencySummary s = w.take();
  EXPECT_EQ(s.count, 200u);
  EXPECT_NEAR(s.p50_ms, 10.0, 1e-9);
  EXPECT_NEAR(s.p99_ms, 19.8, 1e-9);
  EXPECT_NEAR(s.max_ms, 20.0, 1e-9);
  const LatencySummary empty = w.take();
  EXPECT_EQ(empty.count, 0u);
  EXPECT_EQ(empty.p99_ms, 0);
}

TEST(LatencyWindow, KeepsTheNewestSamplesWhenOverfull) {
  LatencyWindow w;
  for (size_t i = 0; i < LatencyWindow::kCapacity; ++i) w.add(1000);
  for (size_t i = 0; i < LatencyWindow::kCapacity; ++i) w.add(1);
  const LatencySummary s = w.take();
  EXPECT_EQ(s.count, 2 * LatencyWindow::kCapacity);
  EXPECT_EQ(s.max_ms, 1);
}

TEST(ProcessStats, ReadsThisProcess) {
  EXPECT_GT(rss_kb(), 0);
  EXPECT_EQ(rss_kb(999999999), -1);
  CpuMeter m;
  volatile double x = 0;
  for (int i = 0; i < 2000000; ++i) x = x + 1e-9 * i;
  const double pct = m.take();
  EXPECT_GT(pct, 0.0);
  EXPECT_GT(monotonic_now_ns(), 0);
}

// What malloc has handed out grows by a live block and shrinks when it is freed; what it holds
// is at least what it handed out.
TEST(ProcessStats, HeapInUseCountsLiveBlocks) {
  const HeapKb before = heap_kb();
  EXPECT_GT(before.in_use, 0);
  EXPECT_GE(before.held, before.in_use);
  constexpr size_t kBytes = 8 << 20;
  std::vector<char>* block = new std::vector<char>(kBytes, 1);
  const HeapKb live = heap_kb();
  EXPECT_GE(live.in_use - before.in_use, static_cast<int64_t>(kBytes / 1024));
  EXPECT_GE(live.held, live.in_use);
  delete block;
  EXPECT_LT(heap_kb().in_use - before.in_use, static_cast<int64_t>(kBytes / 1024 / 2));
}

}  // namespace
}  // namespace stereoflow
