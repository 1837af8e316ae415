#include "daemon/capture/make_source.hpp"

#include "daemon/capture/replay_source.hpp"
#include "daemon/capture/synthetic_source.hpp"
#include "daemon/capture/v4l2_camera.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {

std::unique_ptr<FrameSource> make_source(const SourceConfig& config, Side side,
                                         std::shared_ptr<StartClock> clock, CaptureLog log) {
  const std::string where = side == Side::kLeft ? "cameras.left" : "cameras.right";
  switch (config.kind) {
    case SourceKind::kV4l2:
      if (config.device.empty())
        throw InputError(where + ".device", "a v4l2 camera needs a device path");
      if (config.width <= 0 || config.height <= 0)
        throw InputError(where, "width and height must be positive");
      if (!(config.fps > 0)) throw InputError(where + ".fps", "must be positive");
      return std::make_unique<V4l2Camera>(config, make_linux_v4l2_device(), std::move(log));
    case SourceKind::kReplay:
      if (config.sequence_dir.empty())
        throw InputError(where + ".sequence", "a replay needs a sequence directory");
      return std::make_unique<ReplaySource>(config, side, std::move(clock), std::move(log));
    case SourceKind::kSynthetic:
      return std::make_unique<SyntheticSource>(config, side, std::move(clock));
  }
  throw InputError(where + ".source", "unknown source kind");
}

std::array<std::unique_ptr<FrameSource>, 2> make_stereo_sources(const SourceConfig& left,
                                                                const SourceConfig& right,
                                                                CaptureLog log) {
  auto clock = std::make_shared<StartClock>();
  return {make_source(left, Side::kLeft, clock, log), make_source(right, Side::kRight, clock, log)};
}

}  // namespace stereoflow
