#include "daemon/capture/capture_log.hpp"

#include <cstdio>

namespace stereoflow {

CaptureLog stderr_capture_log() {
  return [](LogLevel level, const std::string& message) {
    // One fprintf per line so lines from the two camera threads do not interleave.
    std::fprintf(stderr, "<%d>%s\n", static_cast<int>(level), message.c_str());
  };
}

}  // namespace stereoflow
