// Test support: runs a shell command and returns its exit code and its output (stdout and
// stderr together).
#pragma once

#include <sys/wait.h>

#include <cstdio>
#include <string>

namespace stereoflow::testing {

struct CommandOutput {
  int code = -1;    ///< exit status; -1 when it did not exit normally
  std::string out;  ///< stdout and stderr
};

inline CommandOutput run_command(const std::string& cmd) {
  CommandOutput r;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return r;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  const int st = ::pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

}  // namespace stereoflow::testing
