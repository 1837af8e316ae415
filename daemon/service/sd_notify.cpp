#include "daemon/service/sd_notify.hpp"

#include <systemd/sd-daemon.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>

namespace stereoflow {

SystemdNotifier::SystemdNotifier() {
  const char* socket = std::getenv("NOTIFY_SOCKET");
  enabled_ = socket != nullptr && socket[0] != '\0';
  uint64_t usec = 0;
  // Checks WATCHDOG_PID against our pid too, so a child process does not inherit the duty.
  if (sd_watchdog_enabled(0, &usec) > 0) watchdog_interval_ = std::chrono::microseconds(usec);
}

bool SystemdNotifier::send(const std::string& message) {
  if (!enabled_) return false;
  // unset_environment = 0: later notifications (WATCHDOG=1, STATUS=) need NOTIFY_SOCKET too.
  return sd_notify(0, message.c_str()) > 0;
}

bool SystemdNotifier::ready() { return send("READY=1"); }

bool SystemdNotifier::status(const std::string& text) {
  std::string line = text;
  std::replace(line.begin(), line.end(), '\n', ' ');
  return send("STATUS=" + line);
}

bool SystemdNotifier::watchdog() { return send("WATCHDOG=1"); }

bool SystemdNotifier::stopping() { return send("STOPPING=1"); }

bool SystemdNotifier::reloading() { return send("RELOADING=1"); }

}  // namespace stereoflow
