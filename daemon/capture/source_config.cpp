#include "daemon/capture/source_config.hpp"

#include "daemon/core/input_error.hpp"

namespace stereoflow {

SourceKind parse_source_kind(const std::string& text, const std::string& where) {
  if (text == "synthetic") return SourceKind::kSynthetic;
  if (text == "v4l2") return SourceKind::kV4l2;
  if (text == "replay") return SourceKind::kReplay;
  throw InputError(where, "expected synthetic, v4l2 or replay, got '" + text + "'");
}

ReplayTimestamps parse_replay_timestamps(const std::string& text, const std::string& where) {
  if (text == "recorded") return ReplayTimestamps::kRecorded;
  if (text == "monotonic") return ReplayTimestamps::kMonotonic;
  throw InputError(where, "expected recorded or monotonic, got '" + text + "'");
}

}  // namespace stereoflow
