// Progress of a long offline run (frames written, frames processed) for the tools' stderr.
#pragma once

#include <cstdint>
#include <cstdio>
#include <string>

namespace stereoflow {

/// On a terminal one line rewritten in place ("\r"); otherwise (a log, a pipe) a plain line at
/// every tenth of the total and at the end, so that logs keep one line per report.
class Progress {
 public:
  /// Reports as "label: done/total unit" on `out`.
  Progress(std::string label, std::string unit, std::FILE* out = stderr);
  /// Called with increasing `done`; the last call has done == total.
  void update(int64_t done, int64_t total);
  bool terminal() const { return terminal_; }

 private:
  std::string label_, unit_;
  std::FILE* out_;
  bool terminal_;
  int64_t last_tenth_ = 0;
};

}  // namespace stereoflow
