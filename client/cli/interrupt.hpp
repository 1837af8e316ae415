// Ctrl-C / SIGTERM handling for stereoflowctl's long-running commands (watch, record, plot):
// the first signal ends the wait so the command can finish cleanly (e.g. stop the recording).
#pragma once

namespace stereoflow::ctl {

/// Installs SIGINT and SIGTERM handlers that set the interrupted flag.
void install_interrupt_handler();
/// True once SIGINT or SIGTERM arrived.
bool interrupted();
/// Sleeps `seconds` (<= 0: until interrupted) or until interrupted, whichever comes first.
void wait_or_interrupted(double seconds);

}  // namespace stereoflow::ctl
