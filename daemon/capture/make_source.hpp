// Builds a camera slot's frame source from its configuration.
#pragma once

#include <array>
#include <memory>

#include "daemon/capture/capture_log.hpp"
#include "daemon/capture/frame_source.hpp"
#include "daemon/capture/source_config.hpp"
#include "daemon/capture/start_clock.hpp"
#include "daemon/core/rectification.hpp"  // Side

namespace stereoflow {

/// The source for camera `side`: V4l2Camera on the real device, ReplaySource on the `side`
/// column of the sequence, or SyntheticSource rendering that camera of the pouring scene.
/// Replay and synthetic sources of one rig must share `clock` to keep their relative timing;
/// make_stereo_sources() does that. Throws InputError for an unusable configuration (no
/// device named, sequence unreadable, unknown scenario); a configured camera that is absent
/// is not an error (it reports down and is retried).
std::unique_ptr<FrameSource> make_source(const SourceConfig& config, Side side,
                                         std::shared_ptr<StartClock> clock = nullptr,
                                         CaptureLog log = stderr_capture_log());

/// Both cameras' sources ([0] left, [1] right) sharing one start clock.
std::array<std::unique_ptr<FrameSource>, 2> make_stereo_sources(
    const SourceConfig& left, const SourceConfig& right, CaptureLog log = stderr_capture_log());

}  // namespace stereoflow
