#include "daemon/service/recorder.hpp"

// This file replaces the global operator new/delete with counting ones over malloc/free (a
// cv::Mat allocation includes its UMatData, allocated with new); GCC cannot see that the pair
// matches.
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"

#include <cstdlib>
#include <filesystem>
#include <new>
#include <random>

#include <gtest/gtest.h>

#include "daemon/core/input_error.hpp"
#include "daemon/io/pair_log.hpp"
#include "daemon/io/pipeline_config.hpp"
#include "daemon/io/sequence.hpp"
#include "recorder_fixtures.hpp"

namespace {
// Counted on the thread that sets the flag only: the recorder's writer thread allocates freely.
thread_local bool t_counting = false;
thread_local long t_allocations = 0;
}  // namespace

void* operator new(std::size_t n) {
  if (t_counting) ++t_allocations;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
// The nothrow forms too (std::stable_sort's temporary buffer uses them): all of them must pair
// with the delete below, or ASan reports an alloc-dealloc mismatch.
void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  if (t_counting) ++t_allocations;
  return std::malloc(n ? n : 1);
}
void* operator new[](std::size_t n, const std::nothrow_t& t) noexcept { return operator new(n, t); }
void operator delete(void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete[](void* p, const std::nothrow_t&) noexcept { std::free(p); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

using testing::noise;
using testing::small_calib;
using testing::temp_dir;

TEST(Recorder, WritesASequenceThatReadsBackExactly) {
  const fs::path root = temp_dir("exact");
  Recorder rec(8);
  rec.start(root / "seq", small_calib(), "png", "pipeline:\n  stereo:\n    row_step: 4\n");
  EXPECT_TRUE(rec.active());
  EXPECT_TRUE(rec.take_started());
  EXPECT_FALSE(rec.take_started());
  // The two cameras' frames arrive independently; rows pair the k-th frame of each.
  const uint64_t id = rec.recording();
  EXPECT_NE(id, 0u);
  for (int i = 0; i < 5; ++i) rec.add_frame(1, id, noise(100 + i), 1003 + i * 10);
  for (int i = 0; i < 6; ++i) rec.add_frame(0, id, noise(i), 1000 + i * 10);
  ControlEntry e;
  e.t_ns = 1020;
  e.kind = ControlEntry::Kind::kSetRoi;
  e.roi.cones.push_back(RoiCone{});
  rec.add_control(e);
  // The flow threads add theirs at their own frames, which may be earlier than the stereo
  // loop's last: control.yaml is in time order all the same.
  ControlEntry restart;
  restart.t_ns = 1013;
  restart.kind = ControlEntry::Kind::kRestartFlow;
  restart.stage = ControlEntry::Stage::kRight;
  rec.add_control(restart);
  rec.add_pair({1000, 1003});
  rec.add_pair({1010, StereoPairer::kUnpaired});
  rec.add_pair({1020, 1003});  // an expired left frame went with an earlier right frame
  const Recorder::Stats s = rec.stop();
  EXPECT_FALSE(rec.active());
  EXPECT_EQ(s.written, 5u);  // the sixth left frame has no right partner row
  EXPECT_EQ(s.dropped, 0u);
  EXPECT_TRUE(s.error.empty()) << s.error;

  const Sequence seq = open_sequence(root / "seq");
  ASSERT_EQ(seq.frames.size(), 5u);
  EXPECT_EQ(seq.frames[3].t_left_ns, 1030);
  EXPECT_EQ(seq.frames[3].t_right_ns, 1033);
  cv::Mat img;
  read_gray(seq.dir / seq.frames[2].right, img);
  EXPECT_EQ(cv::norm(img, noise(102), cv::NORM_INF), 0);
  const auto entries = load_control_script(root / "seq" / "control.yaml");
  ASSERT_EQ(entries.size(), 2u);
  EXPECT_EQ(entries[0].t_ns, 1013);
  EXPECT_EQ(entries[0].kind, ControlEntry::Kind::kRestartFlow);
  EXPECT_EQ(entries[0].stage, ControlEntry::Stage::kRight);
  EXPECT_EQ(entries[1].t_ns, 1020);
  EXPECT_EQ(entries[1].kind, ControlEntry::Kind::kSetRoi);
  // The daemon's configuration file, which the replay reads for what is not a tunable.
  EXPECT_EQ(load_pipeline_config(root / "seq" / "config.yaml").pouring.stereo.row_step, 4);
  const auto pairs = load_pair_log(root / "seq" / "pairs.csv");
  ASSERT_EQ(pairs.size(), 3u);
  EXPECT_EQ(pairs[0].t_left_ns, 1000);
  EXPECT_EQ(pairs[0].t_right_ns, 1003);
  EXPECT_EQ(pairs[1].t_right_ns, StereoPairer::kUnpaired);
  EXPECT_EQ(pairs[2].t_left_ns, 1020);
  EXPECT_EQ(pairs[2].t_right_ns, 1003);
  fs::remove_all(root);
}

TEST(Recorder, RefusesAnExistingDirectoryAndADoubleStart) {
  const fs::path root = temp_dir("refuse");
  Recorder rec(4);
  EXPECT_THROW(rec.start(root, small_calib(), "png"), InputError);  // exists
  rec.start(root / "a", small_calib(), "png");
  EXPECT_THROW(rec.start(root / "b", small_calib(), "png"), InputError);
  rec.stop();
  EXPECT_THROW(rec.start(root / "c", small_calib(), "bmp"), InputError);
  fs::remove_all(root);
}

TEST(Recorder, DropsWhatDoesNotFitAndCountsIt) {
  const fs::path root = temp_dir("drops");
  Recorder rec(2);
  rec.start(root / "seq", small_calib(), "png");
  // Far more than the queues hold, faster than PNG encoding: some must be dropped.
  for (int i = 0; i < 400; ++i) {
    rec.add_frame(0, rec.recording(), noise(i), i * 10);
    rec.add_frame(1, rec.recording(), noise(i + 1), i * 10 + 1);
  }
  const Recorder::Stats s = rec.stop();
  EXPECT_LE(2 * s.written + s.dropped, 800u);
  EXPECT_GE(2 * s.written + s.dropped, 800u - 2);  // at most one unmatched frame per camera queue
  EXPECT_GT(s.dropped, 0u);
  EXPECT_EQ(open_sequence(root / "seq").frames.size(), s.written);
  fs::remove_all(root);
}

// add_frame runs on a flow thread: once start() has returned it copies into frames start()
// allocated (and touched), in the first recording and in later ones (the writer swaps its own
// frame into the slot it takes one from).
TEST(Recorder, AddFrameAllocatesNothingOnTheFlowThread) {
  const fs::path root = temp_dir("alloc");
  Recorder rec(6);
  std::vector<cv::Mat> frames;
  for (int i = 0; i < 12; ++i) frames.push_back(noise(i));
  for (const char* name : {"first", "second"}) {
    rec.start(root / name, small_calib(), "png");
    const uint64_t id = rec.recording();
    long allocations = 0;
    for (int i = 0; i < 12; ++i) {
      t_allocations = 0;
      t_counting = true;
      rec.add_frame(i % 2, id, frames[i], 1000 + i);
      t_counting = false;
      allocations += t_allocations;
    }
    const Recorder::Stats s = rec.stop();
    EXPECT_EQ(allocations, 0) << name << " recording";
    EXPECT_EQ(s.written, 6u) << name << " recording";
  }
  fs::remove_all(root);
}

TEST(Recorder, StopWithoutRecordingIsANoOp) {
  Recorder rec(2);
  const Recorder::Stats s = rec.stop();
  EXPECT_FALSE(s.active);
  EXPECT_EQ(s.written, 0u);
  EXPECT_EQ(rec.recording(), 0u);
  rec.add_frame(0, 0, noise(0), 0);  // ignored
}

TEST(Recorder, WritesEachCamerasFlowStateOfItsRecordingOnly) {
  const fs::path root = temp_dir("state");
  Recorder rec(4);
  rec.set_state_size(0, 5);
  rec.start(root / "a", small_calib(), "png");
  const uint64_t first = rec.recording();
  rec.stop();
  EXPECT_EQ(rec.recording(), 0u);
  rec.start(root / "b", small_calib(), "png");
  const uint64_t second = rec.recording();
  EXPECT_NE(second, first);  // a flow thread that read the old recording is told apart
  // The buffer was allocated (and touched) by start(), at the size announced.
  EXPECT_EQ(rec.state_buffer(0, second)->size(), 5u);
  rec.state_ready(0, 0);  // done with it (for no recording: nothing is written)
  std::vector<uint8_t>* left = rec.state_buffer(0, second);
  ASSERT_NE(left, nullptr);
  EXPECT_EQ(rec.state_buffer(0, second), nullptr);  // one copy at a time
  *left = {1, 2, 3, 4, 5};
  rec.state_ready(0, second);
  EXPECT_EQ(rec.state_buffer(1, first), nullptr);  // of the previous recording: refused
  rec.add_frame(1, first, noise(1), 11);           // ignored too
  rec.add_frame(0, second, noise(0), 10);
  std::vector<uint8_t>* right = rec.state_buffer(1, second);
  ASSERT_NE(right, nullptr);
  *right = {9, 8, 7};
  rec.state_ready(1, second);
  rec.add_frame(1, second, noise(2), 12);
  const Recorder::Stats s = rec.stop();
  EXPECT_TRUE(s.error.empty()) << s.error;
  EXPECT_EQ(s.written, 1u);
  EXPECT_EQ(read_bytes(flow_state_path(root / "b", 0)), (std::vector<uint8_t>{1, 2, 3, 4, 5}));
  EXPECT_EQ(read_bytes(flow_state_path(root / "b", 1)), (std::vector<uint8_t>{9, 8, 7}));
  EXPECT_FALSE(fs::exists(root / "a" / "state"));
  const Sequence seq = open_sequence(root / "b");
  ASSERT_EQ(seq.frames.size(), 1u);
  EXPECT_EQ(seq.frames[0].t_right_ns, 12);
  fs::remove_all(root);
}

}  // namespace
}  // namespace stereoflow
