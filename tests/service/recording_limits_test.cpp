// Recordings are bounded: they stop by themselves at their time, size and free-space limits and
// on a write error (a full disk), and say why.
#include <signal.h>
#include <sys/resource.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/service/recorder.hpp"
#include "daemon_harness.hpp"
#include "recorder_fixtures.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using stereoflow::testing::Daemon;
using stereoflow::testing::scaled;

using testing::noise;
using testing::small_calib;
using testing::temp_dir;
using testing::wait_for;

/// Feeds rows (one frame per camera) one at a time, each once the previous is written, until
/// the recording stops or `max_rows` were written.
void feed_until_stopped(Recorder& rec, int max_rows) {
  const uint64_t id = rec.recording();
  for (int i = 0; i < max_rows && rec.active(); ++i) {
    rec.add_frame(0, id, noise(2 * i), 1000 + i);
    rec.add_frame(1, id, noise(2 * i + 1), 1001 + i);
    wait_for([&] { return !rec.active() || rec.stats().written == static_cast<uint64_t>(i + 1); },
             5000ms);
  }
}

/// RLIMIT_FSIZE for this process while it lives (SIGXFSZ ignored, so writes fail with EFBIG).
struct FileSizeLimit {
  rlimit old{};
  void (*old_handler)(int);
  explicit FileSizeLimit(rlim_t bytes) {
    old_handler = ::signal(SIGXFSZ, SIG_IGN);
    ::getrlimit(RLIMIT_FSIZE, &old);
    rlimit l = old;
    l.rlim_cur = bytes;
    EXPECT_EQ(::setrlimit(RLIMIT_FSIZE, &l), 0);
  }
  ~FileSizeLimit() {
    ::setrlimit(RLIMIT_FSIZE, &old);
    ::signal(SIGXFSZ, old_handler);
  }
};

TEST(RecordingLimits, StopsByItselfAtMaxBytesAndLeavesAReadableSequence) {
  const fs::path root = temp_dir("bytes");
  Recorder rec(8);
  Recorder::Limits lim;
  lim.max_bytes = 20000;  // ~10 rows of two 32x24 noise PNGs
  rec.start(root / "seq", small_calib(), "png", "", lim);
  feed_until_stopped(rec, 1000);
  ASSERT_FALSE(rec.active());
  const Recorder::Stats st = rec.stats();
  EXPECT_NE(st.stopped.find("max_bytes"), std::string::npos) << st.stopped;
  EXPECT_TRUE(st.error.empty()) << st.error;
  EXPECT_GE(st.bytes, lim.max_bytes);
  EXPECT_GT(st.written, 3u);
  EXPECT_LT(st.written, 100u);
  const Recorder::Stats s = rec.stop();  // collects it once
  EXPECT_EQ(s.written, st.written);
  EXPECT_EQ(s.stopped, st.stopped);
  EXPECT_TRUE(rec.stop().dir.empty());
  EXPECT_TRUE(fs::exists(root / "seq" / "control.yaml"));
  EXPECT_TRUE(fs::exists(root / "seq" / "pairs.csv"));
  EXPECT_EQ(open_sequence(root / "seq").frames.size(), st.written);
  fs::remove_all(root);
}

TEST(RecordingLimits, StopsByItselfAtMaxSecondsWithoutFrames) {
  const fs::path root = temp_dir("seconds");
  Recorder rec(8);
  Recorder::Limits lim;
  lim.max_seconds = 0.3;
  rec.start(root / "seq", small_calib(), "png", "", lim);
  EXPECT_TRUE(rec.active());
  ASSERT_TRUE(wait_for([&] { return !rec.active(); }, 10000ms));
  EXPECT_NE(rec.stats().stopped.find("max_seconds"), std::string::npos) << rec.stats().stopped;
  // A new recording starts after one that stopped by itself.
  rec.start(root / "seq2", small_calib(), "png", "", {});
  EXPECT_TRUE(rec.active());
  EXPECT_TRUE(rec.stats().stopped.empty());
  EXPECT_EQ(rec.stop().dir, root / "seq2");
  fs::remove_all(root);
}

TEST(RecordingLimits, RefusesToStartBelowTheMinimumFreeSpace) {
  const fs::path root = temp_dir("free");
  Recorder rec(8);
  Recorder::Limits lim;
  lim.min_free_bytes = uint64_t(1) << 60;  // more than any disk here has
  EXPECT_THROW(rec.start(root / "seq", small_calib(), "png", "", lim), Recorder::NoSpace);
  EXPECT_FALSE(rec.active());
  EXPECT_FALSE(fs::exists(root / "seq"));
  fs::remove_all(root);
}

// A full disk, as the writer sees it: writes that fail. RLIMIT_FSIZE makes them fail with
// EFBIG, as ENOSPC would, without a small file system (mounting one needs privileges the CI
// machine may lack).
TEST(RecordingLimits, AnImageWriteErrorStopsTheRecordingAndIsReported) {
  const fs::path root = temp_dir("full_image");
  Recorder rec(8);
  {
    FileSizeLimit limit(300);  // below one 32x24 noise PNG (~800 bytes), above calib.yaml's lines
    rec.start(root / "seq", small_calib(), "png", "", {});
    feed_until_stopped(rec, 20);
  }
  ASSERT_FALSE(rec.active());
  const Recorder::Stats st = rec.stats();
  EXPECT_EQ(st.written, 0u);
  EXPECT_NE(st.error.find("left/000000.png"), std::string::npos) << st.error;
  EXPECT_EQ(st.stopped.rfind("write error", 0), 0u) << st.stopped;
  rec.stop();
  fs::remove_all(root);
}

TEST(RecordingLimits, AFramesCsvWriteErrorStopsTheRecordingAndIsReported) {
  const fs::path root = temp_dir("full_csv");
  Recorder rec(8);
  {
    // Each image fits; frames.csv (~50 bytes a row) reaches the limit after ~40 rows.
    FileSizeLimit limit(2048);
    rec.start(root / "seq", small_calib(), "png", "", {});
    feed_until_stopped(rec, 1000);
  }
  ASSERT_FALSE(rec.active());
  const Recorder::Stats st = rec.stats();
  EXPECT_NE(st.error.find("frames.csv"), std::string::npos) << st.error;
  EXPECT_GT(st.written, 10u);
  EXPECT_LT(st.written, 100u);
  rec.stop();
  // What was written reads back: every row of frames.csv names images on disk.
  const Sequence seq = open_sequence(root / "seq");
  EXPECT_EQ(seq.frames.size(), st.written);
  fs::remove_all(root);
}

TEST(RecordingLimits, TheDaemonStopsARecordingAtItsLimitAndSaysWhy) {
  Daemon d("  recording_max_seconds: 30\n", "reclimit");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  v1::Request start;
  start.mutable_start_recording()->set_dir("limited");
  start.mutable_start_recording()->set_max_seconds(60);  // above the configuration's: refused
  v1::Reply r;
  ASSERT_TRUE(d.request(start, r));
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().code(), v1::Error::OUT_OF_RANGE);
  EXPECT_EQ(r.error().field(), "start_recording.max_seconds");

  start.mutable_start_recording()->set_max_seconds(0.5);
  ASSERT_TRUE(d.request(start, r));
  ASSERT_TRUE(r.has_start_recording()) << r.error().message();
  v1::Status st;
  ASSERT_TRUE(wait_for(
      [&] {
        st = d.status();
        return !st.recording();
      },
      20000ms))
      << d.log();
  EXPECT_NE(st.recording_stopped().find("max_seconds"), std::string::npos)
      << st.recording_stopped();
  EXPECT_TRUE(st.recording_error().empty()) << st.recording_error();

  v1::Request stop;
  stop.mutable_stop_recording();
  ASSERT_TRUE(d.request(stop, r));
  ASSERT_TRUE(r.has_stop_recording()) << r.error().message();
  EXPECT_NE(r.stop_recording().stopped().find("max_seconds"), std::string::npos);
  // (How many pairs 0.5 s held depends on the machine's load; the byte count is checked above.)
  EXPECT_EQ(r.stop_recording().bytes(), st.recording_bytes());
  EXPECT_TRUE(fs::exists(d.dir() / "rec" / "limited" / "control.yaml"));
  ASSERT_TRUE(d.request(stop, r));
  EXPECT_EQ(r.error().code(), v1::Error::FAILED_PRECONDITION);  // collected once
  EXPECT_EQ(d.stop(), 0) << d.log();
}

TEST(RecordingLimits, TheDaemonRefusesARecordingBelowTheMinimumFreeSpace) {
  Daemon d("  recording_min_free_bytes: 1.0e15\n", "recfree");
  ASSERT_TRUE(d.wait_ready()) << d.log();
  v1::Request start;
  start.mutable_start_recording();
  v1::Reply r;
  ASSERT_TRUE(d.request(start, r));
  ASSERT_TRUE(r.has_error());
  EXPECT_EQ(r.error().code(), v1::Error::FAILED_PRECONDITION);
  EXPECT_NE(r.error().message().find("recording_min_free_bytes"), std::string::npos)
      << r.error().message();
  EXPECT_FALSE(d.status().recording());
  EXPECT_EQ(d.stop(), 0) << d.log();
}

}  // namespace
}  // namespace stereoflow
