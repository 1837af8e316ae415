// Clients that stop reading, on the real stereoflowd (synthetic cameras,
// tests/service/daemon_harness.hpp): a subscriber that never reads its messages. The daemon's
// PUB socket must drop for it at the high-water mark (api.pub_hwm messages), so that its memory
// stays flat however long the subscriber stalls and the other subscribers lose nothing. Every
// wait is for a condition (the daemon's pair counter, a message), never for a period.
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "daemon/service/daemon_config.hpp"
#include "daemon/service/stats.hpp"
#include "service/daemon_harness.hpp"

namespace stereoflow {
namespace {

using namespace std::chrono_literals;
using testing::Daemon;
using testing::Subscriber;
using testing::wait_for;

/// An integer from a /proc/sys file (0 when unreadable).
int64_t proc_sys_int(const char* path) {
  std::ifstream f(path);
  int64_t v = 0;
  f >> v;
  return v;
}

TEST(ClientFaults,
     ASubscriberThatNeverReadsIsDroppedAtTheHighWaterMarkAndTheDaemonsMemoryStaysFlat) {
  Daemon d("", "stalledsub");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  const int hwm = ApiConfig{}.pub_hwm;  // the daemon runs with the default

  // A healthy subscriber beside it: it must lose nothing.
  Subscriber healthy(d.ctx(), d.pub_endpoint(), "flow");
  // The stalled one: it reads one flow update (so its subscription is in place) and then
  // nothing until the end. Its own queue holds one message, its kernel buffer as little as
  // the kernel allows: what it cannot take stays in the daemon's queue for it, or is dropped.
  Subscriber stalled(d.ctx(), d.pub_endpoint(), "flow", /*rcvhwm=*/1);
  stalled.socket().set(zmq::sockopt::rcvbuf, 4096);
  v1::FlowFrame f;
  ASSERT_TRUE(stalled.next_flow(f, 5000ms)) << d.log();
  const uint64_t stall_from = f.header().sequence();
  size_t largest = 0, smallest = SIZE_MAX;  // message sizes, as the healthy subscriber sees them

  std::atomic<bool> done{false};
  std::atomic<uint64_t> healthy_gaps{0}, healthy_n{0}, healthy_bytes{0}, healthy_msgs{0};
  std::thread reader([&] {
    std::string topic, payload;
    uint64_t last = 0;
    v1::FlowFrame h;
    while (!done.load()) {
      if (!healthy.next(topic, payload, 200ms)) continue;
      const size_t bytes = topic.size() + payload.size();
      largest = std::max(largest, bytes);
      smallest = std::min(smallest, bytes);
      healthy_bytes.fetch_add(bytes);
      healthy_msgs.fetch_add(1);
      if (topic != "flow" || !h.ParseFromString(payload)) continue;
      const uint64_t s = h.header().sequence();
      if (last && s != last + 1) healthy_gaps.fetch_add(1);
      last = s;
      healthy_n.fetch_add(1);
    }
  });

  // Each pair is two messages on "flow" (flow, flow.summary). The queue for the stalled
  // subscriber is full after hwm / 2 pairs plus what the kernel buffers; from 2 * hwm pairs on it
  // cannot grow, so neither may the daemon's memory while it publishes another 5 * hwm pairs
  // (25 s of the default 300: 1500 pairs, 3000 messages, the stalled subscriber takes none).
  const auto pairs_reach = [&](uint64_t n) {  // at 60 pairs/s, 2 * hwm pairs take 10 s
    return wait_for([&] { return !d.alive() || d.status().pairs() >= n; }, 120s) && d.alive();
  };
  const uint64_t p0 = d.status().pairs();
  ASSERT_TRUE(pairs_reach(p0 + 2 * hwm)) << d.log();
  const int64_t rss_full = rss_kb(d.pid());
  const uint64_t bytes_full = healthy_bytes.load();
  ASSERT_TRUE(pairs_reach(p0 + 7 * hwm)) << d.log();
  const int64_t rss_later = rss_kb(d.pid());
  const int64_t stall_kb = static_cast<int64_t>((healthy_bytes.load() - bytes_full) / 1024);
  const uint64_t published_before_drain = d.status().pairs();
  ASSERT_TRUE(d.alive()) << d.log();

  // Drain the stalled subscriber until it gets an update published after the stall: what it
  // receives first is what was queued for it. That is at most the daemon's queue (hwm
  // messages), its own (1) and what the kernel's socket buffers held (both directions' default
  // buffer sizes; flow and flow.summary alternate, so in messages of their mean size, with half
  // again for the variation of the point count); everything else was dropped.
  uint64_t contiguous = 0, received = 0, first_after_gap = 0;
  bool in_run = true;
  {
    std::string topic, payload;
    uint64_t last_flow = stall_from;
    v1::FlowFrame g;
    while (stalled.next(topic, payload, 5000ms)) {
      ++received;
      if (in_run) ++contiguous;
      if (topic != "flow" || !g.ParseFromString(payload)) continue;
      const uint64_t s = g.header().sequence();
      if (in_run && s != last_flow + 1) {
        in_run = false;
        --contiguous;  // this one came after the gap
        first_after_gap = s;
      }
      last_flow = s;
      if (s > published_before_drain) break;
    }
  }
  done = true;
  reader.join();

  const int64_t kernel_bytes = proc_sys_int("/proc/sys/net/core/wmem_default") +
                               proc_sys_int("/proc/sys/net/core/rmem_default");
  const double mean_bytes = static_cast<double>(healthy_bytes.load()) /
                            static_cast<double>(std::max<uint64_t>(healthy_msgs.load(), 1));
  const uint64_t bound =
      static_cast<uint64_t>(hwm) + 2 +
      static_cast<uint64_t>(1.5 * static_cast<double>(kernel_bytes) / mean_bytes);
  const uint64_t stalled_messages = 2 * (published_before_drain - stall_from);
  std::printf(
      "stalled subscriber: %llu messages published during the stall (messages %zu..%zu bytes), "
      "%llu delivered before the first gap (bound %llu: pub_hwm %d + kernel %lld bytes), then from "
      "#%llu\n",
      static_cast<unsigned long long>(stalled_messages), smallest, largest,
      static_cast<unsigned long long>(contiguous), static_cast<unsigned long long>(bound), hwm,
      static_cast<long long>(kernel_bytes), static_cast<unsigned long long>(first_after_gap));
  std::printf(
      "daemon RSS %lld kB with the queue full, %lld kB after %d more pairs (%+lld kB; their "
      "messages: %lld kB)\n",
      static_cast<long long>(rss_full), static_cast<long long>(rss_later), 5 * hwm,
      static_cast<long long>(rss_later - rss_full), static_cast<long long>(stall_kb));

  ASSERT_GT(received, 0u) << "the stalled subscriber got nothing back when it read again";
  EXPECT_FALSE(in_run)
      << "every message of the stall was kept for the subscriber that did not read";
  EXPECT_LE(contiguous, bound) << "more than the high-water mark was queued for it";
  // Kept for the stalled subscriber, the 5 * hwm pairs' messages would have grown the daemon by
  // their size (as the healthy subscriber counted it). The bounded queue holds no more memory at
  // the end than when it was first full; what the allocator moves meanwhile (up to ~3 MB in a
  // minute on a loaded machine, with or without a stalled subscriber) stays under a quarter of it.
  ASSERT_GT(stall_kb, 8 * 1024)
      << "too few bytes published to tell a bounded queue from an unbounded one";
  EXPECT_LE(rss_later - rss_full, stall_kb / 4)
      << "the daemon's memory grew while the subscriber stalled (by " << stall_kb
      << " kB if it kept every message)";
  EXPECT_GT(healthy_n.load(), static_cast<uint64_t>(5 * hwm)) << "the healthy subscriber";
  EXPECT_EQ(healthy_gaps.load(), 0u) << "the healthy subscriber lost messages to the stalled one";
  EXPECT_EQ(d.stop(), 0) << d.log();
}

}  // namespace
}  // namespace stereoflow
