// Health counters of the running daemon: latency windows with percentiles, and process CPU and
// memory use. Reported once per status period.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <mutex>
#include <string>

namespace stereoflow {

/// Percentiles of the samples added since the last take().
struct LatencySummary {
  double p50_ms = 0, p99_ms = 0, max_ms = 0;
  uint64_t count = 0;
};

/// A window of latency samples (ms). add() is cheap and allocation-free (a fixed ring: beyond
/// kCapacity samples per period the oldest are overwritten, which at 60 Hz needs a period over
/// a minute). take() computes the percentiles and starts a new window. Thread-safe.
class LatencyWindow {
 public:
  static constexpr size_t kCapacity = 4096;
  void add(double ms);
  LatencySummary take();

 private:
  std::mutex mu_;
  std::array<double, kCapacity> samples_{};
  std::array<double, kCapacity> scratch_{};
  size_t n_ = 0;        // samples in the window (<= kCapacity)
  size_t next_ = 0;     // ring write position
  uint64_t count_ = 0;  // samples added in the window, including overwritten ones
};

/// Nearest-rank percentile (q in [0, 1]) of `v[0..n)`; reorders v. 0 when n == 0.
double percentile(double* v, size_t n, double q);

/// CPU time of this process (all threads), ns.
int64_t process_cpu_ns();

/// Resident set size of process `pid` (0 = this process) in kB from /proc/PID/status VmRSS;
/// -1 when unreadable.
int64_t rss_kb(int pid = 0);

/// This process's heap as malloc sees it (glibc mallinfo2, all arenas and mmapped blocks), kB:
/// `in_use` handed out and not freed, `held` obtained from the kernel (in use + free inside).
/// A leak grows `in_use`; RSS may also grow while both stay put, as malloc touches pages it
/// already holds (docs/benchmarks.md, "The chaos soak").
struct HeapKb {
  int64_t in_use = 0;
  int64_t held = 0;
};
HeapKb heap_kb();

/// CPU use between two calls: process CPU time / wall time, in percent of one core.
class CpuMeter {
 public:
  CpuMeter();
  double take();

 private:
  int64_t wall0_, cpu0_;
};

}  // namespace stereoflow
