// The systemd notification protocol (sd_notify(3)) for a Type=notify service: READY=1 once
// the pipeline produces results, STATUS=... lines for `systemctl status`, WATCHDOG=1 from the
// processing loop, STOPPING=1 at shutdown. Without NOTIFY_SOCKET (not started by systemd)
// every call is a no-op, so the daemon runs the same from a terminal.
#pragma once

#include <chrono>
#include <string>

namespace stereoflow {

/// Sends notifications to the service manager through libsystemd's sd_notify(). Cheap and
/// callable from any thread; each call is one datagram.
class SystemdNotifier {
 public:
  /// Reads NOTIFY_SOCKET / WATCHDOG_USEC / WATCHDOG_PID once, at construction.
  SystemdNotifier();

  /// True when started by systemd with a notification socket.
  bool enabled() const { return enabled_; }
  /// "READY=1": startup finished (cameras stream and the first frame was processed).
  bool ready();
  /// "STATUS=<text>": one line shown by `systemctl status`; newlines are replaced by spaces.
  bool status(const std::string& text);
  /// "WATCHDOG=1": keep-alive; send it only while frames progress so that a stalled loop
  /// trips WatchdogSec.
  bool watchdog();
  /// "STOPPING=1": shutdown started.
  bool stopping();
  /// "RELOADING=1" before a SIGHUP reload, ready() again after it.
  bool reloading();
  /// The watchdog period systemd expects (WatchdogSec), zero when the watchdog is off for
  /// this process. Send watchdog() at least every half of it.
  std::chrono::microseconds watchdog_interval() const { return watchdog_interval_; }

  /// Sends an arbitrary assignment list ("KEY=value\n..."). False when nothing was sent
  /// (disabled or the socket refused); notifications are best-effort by design.
  bool send(const std::string& message);

 private:
  bool enabled_ = false;
  std::chrono::microseconds watchdog_interval_{0};
};

}  // namespace stereoflow
