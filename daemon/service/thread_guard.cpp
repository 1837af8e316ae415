#include "daemon/service/thread_guard.hpp"

#include <exception>

#include "daemon/service/log.hpp"

namespace stereoflow {

bool ThreadGuard::run(const std::string& name, const std::function<void()>& body) noexcept {
  try {
    body();
    return true;
  } catch (const std::exception& e) {
    record(name, e.what());
  } catch (...) {
    record(name, "an exception that is not a std::exception");
  }
  return false;
}

void ThreadGuard::record(const std::string& name, const char* what) noexcept {
  try {
    logf(LogLevel::kError, "thread %s failed: %s; the service is unhealthy (no watchdog pings)",
         name.c_str(), what);
    std::lock_guard<std::mutex> lock(mu_);
    failures_.push_back(name + ": " + what);
  } catch (...) {
    // Out of memory while reporting: the flag below still stops the watchdog.
  }
  failed_.store(true, std::memory_order_release);
}

std::vector<std::string> ThreadGuard::failures() const {
  std::lock_guard<std::mutex> lock(mu_);
  return failures_;
}

}  // namespace stereoflow
