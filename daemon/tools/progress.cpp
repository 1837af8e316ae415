#include "daemon/tools/progress.hpp"

#include <unistd.h>

#include <utility>

namespace stereoflow {

Progress::Progress(std::string label, std::string unit, std::FILE* out)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      out_(out),
      terminal_(::isatty(::fileno(out)) == 1) {}

void Progress::update(int64_t done, int64_t total) {
  const auto d = static_cast<long long>(done), t = static_cast<long long>(total);
  if (terminal_) {
    std::fprintf(out_, "\r%s: %lld/%lld %s", label_.c_str(), d, t, unit_.c_str());
    if (done >= total) std::fputc('\n', out_);
  } else {
    const int64_t tenth = total > 0 ? done * 10 / total : 10;
    if (tenth == last_tenth_ && done < total) return;
    last_tenth_ = tenth;
    std::fprintf(out_, "%s: %lld/%lld %s\n", label_.c_str(), d, t, unit_.c_str());
  }
  std::fflush(out_);
}

}  // namespace stereoflow
