// The top of every daemon worker thread: an exception that escapes a thread's loop is logged
// and the thread is recorded as failed instead of ending the process (std::terminate). The
// daemon then stops its watchdog pings, so systemd restarts the service (docs/service.md).
#pragma once

#include <atomic>
#include <functional>
#include <mutex>
#include <string>
#include <vector>

namespace stereoflow {

class ThreadGuard {
 public:
  /// Runs `body` on the calling thread; true when it returned, false when it threw (the
  /// exception is logged and "name: what" recorded). Never throws.
  bool run(const std::string& name, const std::function<void()>& body) noexcept;
  /// True once any thread failed.
  bool any_failed() const { return failed_.load(std::memory_order_acquire); }
  /// "name: what" of every failed thread, in the order they failed.
  std::vector<std::string> failures() const;

 private:
  void record(const std::string& name, const char* what) noexcept;

  mutable std::mutex mu_;
  std::vector<std::string> failures_;
  std::atomic<bool> failed_{false};
};

}  // namespace stereoflow
