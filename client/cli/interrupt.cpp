#include "interrupt.hpp"

#include <csignal>

#include <chrono>
#include <thread>

namespace stereoflow::ctl {
namespace {

volatile std::sig_atomic_t g_interrupted = 0;

extern "C" void on_signal(int) { g_interrupted = 1; }

}  // namespace

void install_interrupt_handler() {
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
}

bool interrupted() { return g_interrupted != 0; }

void wait_or_interrupted(double seconds) {
  using clock = std::chrono::steady_clock;
  const auto end = clock::now() + std::chrono::duration_cast<clock::duration>(
                                      std::chrono::duration<double>(seconds > 0 ? seconds : 0));
  while (!interrupted() && (seconds <= 0 || clock::now() < end)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

}  // namespace stereoflow::ctl
