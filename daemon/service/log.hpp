// The daemon's logger: one line per message on stderr with a journald priority prefix ("<6>",
// sd-daemon(3)), so journald assigns levels when the daemon runs under systemd and a terminal
// still shows readable lines.
#pragma once

#include <string>

#include "daemon/capture/capture_log.hpp"  // LogLevel, CaptureLog

namespace stereoflow {

/// Messages less important than `level` are dropped (kDebug shows everything).
void set_log_level(LogLevel level);
LogLevel log_level();

/// Parses "error" | "warning" | "notice" | "info" | "debug"; false when unknown.
bool parse_log_level(const std::string& text, LogLevel& out);
const char* log_level_name(LogLevel level);

/// Writes one line; callable from any thread (a single write per line, so lines never mix).
void log_line(LogLevel level, const std::string& message);
/// printf-style convenience.
void logf(LogLevel level, const char* fmt, ...) __attribute__((format(printf, 2, 3)));

/// A capture log sink that goes through this logger (and its level).
CaptureLog service_capture_log();

}  // namespace stereoflow
