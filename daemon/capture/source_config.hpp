// What one camera's frame source is, as the daemon's configuration describes it. The service
// fills this from YAML (cameras.left / cameras.right); make_source() turns it into a source.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>

namespace stereoflow {

/// Which kind of producer feeds a camera slot.
enum class SourceKind {
  kSynthetic,  ///< the pouring scene rendered in real time (the default: no hardware needed)
  kV4l2,       ///< a USB (UVC) camera through Video4Linux2
  kReplay,     ///< one column of a recorded sequence directory
};

/// Which timestamps a replay delivers.
enum class ReplayTimestamps {
  kRecorded,   ///< the recorded t_left_ns / t_right_ns: a replay reproduces recorded results
  kMonotonic,  ///< CLOCK_MONOTONIC now, at delivery (for mixing with live pose streams)
};

/// Configuration of one camera's source. Fields irrelevant to `kind` are ignored.
struct SourceConfig {
  SourceKind kind = SourceKind::kSynthetic;

  // --- V4L2 ---------------------------------------------------------------------------
  /// /dev/videoN, /dev/v4l/by-id/... or /dev/v4l/by-path/... (symlinks are resolved and both
  /// names reported). by-path names the USB port: use it for two identical cameras.
  std::string device;
  int width = 640;    ///< requested image width, px (the driver may adjust; the result is logged)
  int height = 480;   ///< requested image height, px
  double fps = 60.0;  ///< requested frame rate, frames per second
  /// "auto" (MJPG, then YUYV, then GREY — MJPEG first because two 640x480 YUYV streams at
  /// 60 FPS exceed USB 2.0), or a FourCC: "MJPG", "YUYV", "GREY".
  std::string pixel_format = "auto";
  int buffer_count = 4;  ///< mmap buffers requested; few, so frames stay fresh
  /// Camera controls by name, applied after the format and read back. Names are the V4L2
  /// control names in snake_case ("brightness", "gain", "exposure_auto", "white_balance_
  /// temperature", ...) plus aliases (see docs/capture.md): "exposure_time_us" (µs),
  /// "exposure" = "auto" | "manual". Values are integers, true/false, or a menu item name.
  std::map<std::string, std::string> controls;
  /// No frame for this long while streaming -> the camera counts as down and is reopened, s.
  double stall_timeout_s = 1.0;
  double reconnect_min_s = 0.1;  ///< first reopen delay after a failure, s (doubles each try)
  double reconnect_max_s = 5.0;  ///< cap of the reopen delay, s

  // --- replay -------------------------------------------------------------------------
  std::filesystem::path sequence_dir;  ///< a sequence directory (docs/formats.md)
  /// Paced by the recorded timestamps (true) or as fast as the consumer takes frames (false).
  bool realtime = true;
  bool loop = false;  ///< start over at the end (timestamps keep increasing)
  ReplayTimestamps replay_timestamps = ReplayTimestamps::kRecorded;

  // --- synthetic ----------------------------------------------------------------------
  std::string scenario = "water_path";  ///< pouring_scenario() name (daemon/sim/pouring_scene.hpp)
  uint64_t seed = 1;                    ///< scene seed; both sides use the same value
  /// Pouring scenes: plays the scene this many times slower (1..100; 1 = real time). Frame i is
  /// due (and stamped) (slow_motion - 1) * i frame periods later than in real time; the images,
  /// the frame indices and the two cameras' offset and jitter stay those of real time, so the
  /// pairs and the per-frame results do not change, only the rate (60 / slow_motion frames/s).
  /// For builds that cannot keep up with 60 FPS (the sanitizer test passes).
  double slow_motion = 1.0;
  /// Pouring scenes: the right camera's capture delay after the left, ms, 0 up to one frame
  /// (16.67 ms); negative: the scene's, drawn from the seed. Both cameras must agree.
  double right_offset_ms = -1.0;
};

/// Parses "synthetic" | "v4l2" | "replay". Throws InputError naming `where`.
SourceKind parse_source_kind(const std::string& text, const std::string& where);
/// Parses "recorded" | "monotonic". Throws InputError naming `where`.
ReplayTimestamps parse_replay_timestamps(const std::string& text, const std::string& where);

}  // namespace stereoflow
