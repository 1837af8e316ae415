// The sequence directory (docs/formats.md): what SequenceWriter writes, open_sequence reads back
// frame for frame; frames.csv rows that break the format are refused naming the file and line;
// truth.csv and point files read back what was written.
#include "daemon/io/sequence.hpp"

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "scratch_dir_test.hpp"

namespace stereoflow {
namespace {

namespace fs = std::filesystem;

StereoCalibration calibration(cv::Size size) {
  StereoCalibration c;
  c.image_size = size;
  c.K1 = {300, 0, size.width / 2.0, 0, 300, size.height / 2.0, 0, 0, 1};
  c.K2 = c.K1;
  return c;
}

class SequenceIo : public testing::ScratchDirTest {
 protected:
  // A sequence of `n` frames of 32x24 whose right camera runs 3 ms behind.
  void write_sequence(int n) {
    SequenceWriter w(dir_, calibration({32, 24}));
    for (int i = 0; i < n; ++i) {
      const cv::Mat left(24, 32, CV_8UC1, cv::Scalar(10 * i)),
          right(24, 32, CV_8UC1, cv::Scalar(5 * i));
      EXPECT_EQ(w.add(left, right, 1'000'000'000LL + i * 16'666'667LL,
                      1'003'000'000LL + i * 16'666'667LL),
                i);
    }
  }
  void replace_frames_csv(const std::string& text) {
    std::ofstream(dir_ / "frames.csv", std::ios::binary | std::ios::trunc) << text;
  }
};

TEST_F(SequenceIo, WhatTheWriterWritesReadsBackFrameForFrame) {
  write_sequence(3);
  const Sequence s = open_sequence(dir_);
  EXPECT_EQ(s.calib.image_size, cv::Size(32, 24));
  ASSERT_EQ(s.frames.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const SequenceFrame& f = s.frames[static_cast<size_t>(i)];
    EXPECT_EQ(f.index, i);
    EXPECT_EQ(f.t_left_ns, 1'000'000'000LL + i * 16'666'667LL);
    EXPECT_EQ(f.t_right_ns - f.t_left_ns, 3'000'000);
    cv::Mat left, right;
    read_gray(dir_ / f.left, left, s.calib.image_size);
    read_gray(dir_ / f.right, right, s.calib.image_size);
    EXPECT_EQ(cv::countNonZero(left != 10 * i), 0);
    EXPECT_EQ(cv::countNonZero(right != 5 * i), 0);
  }
}

TEST_F(SequenceIo, AnImageOfAnotherSizeThanTheCalibrationIsRefused) {
  write_sequence(1);
  const Sequence s = open_sequence(dir_);
  cv::Mat img;
  const std::string e = error_of([&] { read_gray(dir_ / s.frames[0].left, img, {64, 48}); });
  EXPECT_NE(e.find("image is 32x24, calibration says 64x48"), std::string::npos) << e;
  EXPECT_NE(error_of([&] { read_gray(dir_ / "left/999999.png", img); }).find("999999.png"),
            std::string::npos);
}

TEST_F(SequenceIo, RowsThatBreakTheFormatAreRefusedNamingTheLine) {
  write_sequence(1);
  const std::string header = "index,left,right,t_left_ns,t_right_ns\n";
  const std::string row0 = "0,left/000000.png,right/000000.png,100,103\n";
  const std::string csv = (dir_ / "frames.csv").string();
  struct Case {
    std::string second_row, message;
  };
  for (const Case& c : {Case{"0,left/a.png,right/a.png,200,203\n", "index does not increase"},
                        Case{"1,left/a.png,right/a.png,100,203\n", "t_left_ns is not strictly"},
                        Case{"1,left/a.png,right/a.png,200,103\n", "t_right_ns is not strictly"},
                        Case{"1,,right/a.png,200,203\n", "empty image path"},
                        Case{"1,left/a.png,right/a.png,2e2,203\n", "column t_left_ns"}}) {
    replace_frames_csv(header + row0 + c.second_row);
    const std::string e = error_of([&] { open_sequence(dir_); });
    EXPECT_NE(e.find(csv + ":3"), std::string::npos) << c.second_row << e;
    EXPECT_NE(e.find(c.message), std::string::npos) << c.second_row << e;
  }
  replace_frames_csv(header);
  EXPECT_NE(error_of([&] { open_sequence(dir_); }).find("no frames"), std::string::npos);
  EXPECT_NE(error_of([&] { open_sequence(dir_ / "absent"); }).find("absent"), std::string::npos);
}

// A recorder killed mid-row leaves the last row without its newline: the sequence reads up to
// the last whole row.
TEST_F(SequenceIo, ARowCutShortIsNotRead) {
  write_sequence(2);
  std::ofstream(dir_ / "frames.csv", std::ios::app) << "2,left/000002.png,right/00";
  EXPECT_EQ(open_sequence(dir_).frames.size(), 2u);
}

TEST_F(SequenceIo, TruthAndPointFilesReadBackWhatWasWritten) {
  fs::create_directories(dir_);
  const std::vector<cv::Point3f> pts{{0.1f, -0.2f, 0.75f}, {1e-5f, 2.5f, -3.f}};
  write_points_csv(dir_ / "p.csv", pts);
  const std::vector<cv::Point3f> back = read_points_csv(dir_ / "p.csv");
  ASSERT_EQ(back.size(), pts.size());
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_LT(cv::norm(back[i] - pts[i]), 1e-5);

  std::ofstream(dir_ / "truth.csv") << "index,t_ns,flow,avg_x,avg_y,avg_z,n_visible\n"
                                    << "0,100,0,,,,0\n"
                                    << "1,200,1,0.1,0.2,0.3,42\n";
  const std::vector<TruthRow> t = read_truth(dir_ / "truth.csv");
  ASSERT_EQ(t.size(), 2u);
  EXPECT_FALSE(t[0].flow);  // no average without flow: its empty fields are not read
  EXPECT_TRUE(t[1].flow);
  EXPECT_EQ(t[1].t_ns, 200);
  EXPECT_DOUBLE_EQ(t[1].avg[2], 0.3);
  EXPECT_EQ(t[1].n_visible, 42);
}

}  // namespace
}  // namespace stereoflow
