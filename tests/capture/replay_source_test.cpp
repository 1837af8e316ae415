// ReplaySource on small sequence directories written in the test with SequenceWriter.
#include "daemon/capture/replay_source.hpp"

#include <unistd.h>

#include <filesystem>

#include <gtest/gtest.h>

#include "daemon/core/input_error.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

struct TempSeq {
  fs::path dir;
  std::vector<int64_t> t_left, t_right;
  explicit TempSeq(const std::string& tag, std::vector<int64_t> tl, std::vector<int64_t> tr)
      : t_left(std::move(tl)), t_right(std::move(tr)) {
    dir = fs::temp_directory_path() / ("sf_replay_" + tag + "_" + std::to_string(::getpid()));
    fs::remove_all(dir);
    StereoCalibration calib;
    calib.image_size = {32, 24};
    calib.K1 = calib.K2 = {30, 0, 16, 0, 30, 12, 0, 0, 1};
    SequenceWriter w(dir, calib, "png");
    for (size_t i = 0; i < t_left.size(); ++i) {
      // Left frames are 10*i, right frames 10*i + 5: each side must read its own column.
      w.add(cv::Mat(24, 32, CV_8UC1, cv::Scalar(double(10 * i))),
            cv::Mat(24, 32, CV_8UC1, cv::Scalar(double(10 * i + 5))), t_left[i], t_right[i]);
    }
  }
  ~TempSeq() { fs::remove_all(dir); }
  SourceConfig config(bool realtime, bool loop = false) const {
    SourceConfig c;
    c.kind = SourceKind::kReplay;
    c.sequence_dir = dir;
    c.realtime = realtime;
    c.loop = loop;
    return c;
  }
};

CaptureLog quiet() {
  return [](LogLevel, const std::string&) {};
}

constexpr std::chrono::milliseconds kWait{200};

TEST(ReplaySource, EachSideReadsItsOwnColumnWithItsRecordedTimestamps) {
  TempSeq seq("cols", {1'000'000'000, 1'016'000'000, 1'033'000'000},
              {1'004'000'000, 1'021'000'000, 1'037'000'000});
  for (const Side side : {Side::kLeft, Side::kRight}) {
    ReplaySource src(seq.config(false), side, nullptr, quiet());
    EXPECT_EQ(src.state(), SourceState::kStarting);
    CapturedFrame f;
    for (int i = 0; i < 3; ++i) {
      ASSERT_TRUE(src.next(f, kWait));
      EXPECT_EQ(f.sequence, uint64_t(i));
      EXPECT_EQ(f.t_ns, side == Side::kLeft ? seq.t_left[i] : seq.t_right[i]);
      EXPECT_EQ(f.gray.at<uint8_t>(3, 3), 10 * i + (side == Side::kLeft ? 0 : 5));
      EXPECT_EQ(src.state(), SourceState::kStreaming);
    }
    EXPECT_FALSE(src.next(f, kWait));
    EXPECT_EQ(src.state(), SourceState::kEnded);
    EXPECT_EQ(src.dropped(), 0u);
  }
}

TEST(ReplaySource, LoopingKeepsTimestampsAndSequenceIncreasing) {
  TempSeq seq("loop", {0, 10'000'000, 20'000'000}, {3'000'000, 13'000'000, 23'000'000});
  ReplaySource left(seq.config(false, true), Side::kLeft, nullptr, quiet());
  ReplaySource right(seq.config(false, true), Side::kRight, nullptr, quiet());
  CapturedFrame l, r;
  int64_t last_l = -1;
  for (int i = 0; i < 8; ++i) {
    ASSERT_TRUE(left.next(l, kWait));
    ASSERT_TRUE(right.next(r, kWait));
    EXPECT_GT(l.t_ns, last_l);
    last_l = l.t_ns;
    EXPECT_EQ(l.sequence, uint64_t(i));
    EXPECT_EQ(r.t_ns - l.t_ns, 3'000'000) << "the recorded skew survives the wrap";
    EXPECT_EQ(l.gray.at<uint8_t>(0, 0), 10 * (i % 3));
  }
  // One pass spans first..last plus one frame interval: 30 ms.
  EXPECT_EQ(l.t_ns, 7 % 3 * 10'000'000 + 2 * 30'000'000);
  EXPECT_EQ(left.state(), SourceState::kStreaming);
}

TEST(ReplaySource, RealtimePacingSharesOneStartClockSoSkewIsKept) {
  // Monotonic stamps in real-time mode are the scheduled delivery times, so the pacing
  // arithmetic can be checked exactly, without measuring the wall clock.
  TempSeq seq("pace", {100'000'000, 120'000'000, 140'000'000},
              {107'000'000, 127'000'000, 147'000'000});
  auto clock = std::make_shared<StartClock>();
  SourceConfig cfg = seq.config(true);
  cfg.replay_timestamps = ReplayTimestamps::kMonotonic;
  ReplaySource left(cfg, Side::kLeft, clock, quiet());
  ReplaySource right(cfg, Side::kRight, clock, quiet());
  CapturedFrame l, r;
  for (int i = 0; i < 3; ++i) {
    ASSERT_TRUE(right.next(r, kWait));  // the right side asks first: it still waits its turn
    ASSERT_TRUE(left.next(l, kWait));
    EXPECT_EQ(l.t_ns, clock->anchor_ns() + i * 20'000'000);
    EXPECT_EQ(r.t_ns - l.t_ns, 7'000'000);
  }
}

TEST(ReplaySource, RealtimeDoesNotDeliverEarlyAndKeepsTheFrame) {
  TempSeq seq("early", {0, 3'600'000'000'000},
              {0, 3'600'000'000'000});  // second frame: an hour later
  ReplaySource src(seq.config(true), Side::kLeft, nullptr, quiet());
  CapturedFrame f;
  ASSERT_TRUE(src.next(f, kWait));
  EXPECT_FALSE(src.next(f, std::chrono::milliseconds(10)));
  EXPECT_EQ(src.state(), SourceState::kStreaming);
  EXPECT_EQ(src.dropped(), 0u);
}

TEST(ReplaySource, UnreadableImageIsSkippedAndCounted) {
  TempSeq seq("missing", {0, 10, 20}, {5, 15, 25});
  fs::remove(seq.dir / "left" / "000001.png");
  ReplaySource src(seq.config(false), Side::kLeft, nullptr, quiet());
  CapturedFrame f;
  ASSERT_TRUE(src.next(f, kWait));
  ASSERT_TRUE(src.next(f, kWait));
  EXPECT_EQ(f.sequence, 2u);
  EXPECT_EQ(src.dropped(), 1u);
}

TEST(ReplaySource, MissingSequenceIsAnInputError) {
  SourceConfig c;
  c.kind = SourceKind::kReplay;
  c.sequence_dir = "/nonexistent/sequence";
  EXPECT_THROW(ReplaySource(c, Side::kLeft, nullptr, quiet()), InputError);
}

}  // namespace
}  // namespace stereoflow
