// make_source(): the configuration picks the source; bad configurations are InputErrors.
// The V4L2 cases here use the real kernel (LinuxV4l2Device) on nodes that exist on any
// machine but are no camera.
#include "daemon/capture/make_source.hpp"

#include <gtest/gtest.h>

#include "daemon/capture/v4l2_camera.hpp"
#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

struct Log {
  std::vector<std::string> lines;
  CaptureLog sink() {
    return [this](LogLevel, const std::string& m) { lines.push_back(m); };
  }
  bool contains(const std::string& s) const {
    for (const auto& l : lines) {
      if (l.find(s) != std::string::npos) return true;
    }
    return false;
  }
};

SourceConfig v4l2(const std::string& device) {
  SourceConfig c;
  c.kind = SourceKind::kV4l2;
  c.device = device;
  return c;
}

TEST(MakeSource, DefaultConfigurationIsTheSyntheticScene) {
  const SourceConfig c;
  EXPECT_EQ(c.kind, SourceKind::kSynthetic);
  auto src = make_source(c, Side::kRight);
  EXPECT_EQ(src->name(), "synthetic:water_path:right");
}

TEST(MakeSource, V4l2WithoutDeviceIsAnInputErrorNamingTheKey) {
  try {
    make_source(v4l2(""), Side::kLeft);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_EQ(e.where(), "cameras.left.device");
  }
}

TEST(MakeSource, AbsentCameraIsDownAndNextReturnsWithinItsTimeout) {
  Log log;
  auto src = make_source(v4l2("/dev/v4l/by-path/no-such-port-video-index0"), Side::kLeft, nullptr,
                         log.sink());
  CapturedFrame f;
  EXPECT_FALSE(src->next(f, std::chrono::milliseconds(20)));
  EXPECT_EQ(src->state(), SourceState::kDown);
  EXPECT_TRUE(log.contains("not present"));
}

TEST(MakeSource, CharacterDeviceThatIsNoCameraIsRefused) {
  Log log;
  auto src = make_source(v4l2("/dev/null"), Side::kLeft, nullptr, log.sink());
  CapturedFrame f;
  EXPECT_FALSE(src->next(f, std::chrono::milliseconds(20)));
  EXPECT_EQ(src->state(), SourceState::kDown);
  EXPECT_TRUE(log.contains("is not a V4L2 device")) << (log.lines.empty() ? "" : log.lines.back());
}

TEST(MakeSource, ParsesKindsAndRejectsOthers) {
  EXPECT_EQ(parse_source_kind("v4l2", "cameras.left.source"), SourceKind::kV4l2);
  EXPECT_EQ(parse_source_kind("replay", "x"), SourceKind::kReplay);
  EXPECT_EQ(parse_replay_timestamps("monotonic", "x"), ReplayTimestamps::kMonotonic);
  EXPECT_THROW(parse_source_kind("usb", "cameras.left.source"), InputError);
  EXPECT_THROW(parse_replay_timestamps("wall", "x"), InputError);
}

}  // namespace
}  // namespace stereoflow
