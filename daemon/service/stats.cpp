#include "daemon/service/stats.hpp"

#include <malloc.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>

#include "daemon/capture/start_clock.hpp"

namespace stereoflow {

void LatencyWindow::add(double ms) {
  std::lock_guard<std::mutex> lock(mu_);
  samples_[next_] = ms;
  next_ = (next_ + 1) % kCapacity;
  if (n_ < kCapacity) ++n_;
  ++count_;
}

LatencySummary LatencyWindow::take() {
  size_t n;
  LatencySummary s;
  {
    std::lock_guard<std::mutex> lock(mu_);
    n = n_;
    std::copy(samples_.begin(), samples_.begin() + static_cast<std::ptrdiff_t>(n),
              scratch_.begin());
    s.count = count_;
    n_ = next_ = 0;
    count_ = 0;
  }
  if (n == 0) return s;
  s.max_ms = *std::max_element(scratch_.begin(), scratch_.begin() + static_cast<std::ptrdiff_t>(n));
  s.p99_ms = percentile(scratch_.data(), n, 0.99);
  s.p50_ms = percentile(scratch_.data(), n, 0.50);
  return s;
}

double percentile(double* v, size_t n, double q) {
  if (n == 0) return 0;
  // Nearest rank: the smallest value with at least q of the samples at or below it.
  size_t rank = static_cast<size_t>(q * static_cast<double>(n) + 0.999999);
  rank = std::clamp<size_t>(rank, 1, n) - 1;
  std::nth_element(v, v + rank, v + n);
  return v[rank];
}

int64_t process_cpu_ns() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

int64_t rss_kb(int pid) {
  std::ifstream f(pid == 0 ? std::string("/proc/self/status")
                           : "/proc/" + std::to_string(pid) + "/status");
  std::string key;
  while (f >> key) {
    if (key == "VmRSS:") {
      int64_t kb = -1;
      f >> kb;
      return kb;
    }
    f.ignore(1 << 16, '\n');
  }
  return -1;
}

HeapKb heap_kb() {
  const struct mallinfo2 m = mallinfo2();
  return {static_cast<int64_t>((m.uordblks + m.hblkhd) / 1024),
          static_cast<int64_t>((m.arena + m.hblkhd) / 1024)};
}

CpuMeter::CpuMeter() : wall0_(monotonic_now_ns()), cpu0_(process_cpu_ns()) {}

double CpuMeter::take() {
  const int64_t wall = monotonic_now_ns(), cpu = process_cpu_ns();
  const double pct =
      wall > wall0_ ? 100.0 * static_cast<double>(cpu - cpu0_) / static_cast<double>(wall - wall0_)
                    : 0.0;
  wall0_ = wall;
  cpu0_ = cpu;
  return pct;
}

}  // namespace stereoflow
