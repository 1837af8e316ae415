// Where capture reports what it negotiated and what went wrong. The daemon may route these
// into its own logger; by default they go to stderr with journald priority prefixes ("<6>"),
// which journald turns into log levels when the daemon runs under systemd.
#pragma once

#include <functional>
#include <string>

namespace stereoflow {

/// syslog priorities, as journald reads them from a "<N>" line prefix.
enum class LogLevel { kError = 3, kWarning = 4, kNotice = 5, kInfo = 6, kDebug = 7 };

/// A sink for capture messages. Must be callable from the camera's thread.
using CaptureLog = std::function<void(LogLevel, const std::string&)>;

/// The default sink: one "<N>message" line per call on stderr.
CaptureLog stderr_capture_log();

}  // namespace stereoflow
