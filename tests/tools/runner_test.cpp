// stereoflow-run on bad input: every case names the file (and line) and exits with code 2,
// never crashes. Also: a clean sequence runs and writes one results row per left frame.
#include "daemon/tools/runner.hpp"

#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "daemon/core/input_error.hpp"
#include "daemon/io/calibration_io.hpp"
#include "daemon/io/sequence.hpp"
#include "daemon/tools/results_io.hpp"

namespace stereoflow {
namespace {
namespace fs = std::filesystem;

const std::string kRun = std::string(STEREOFLOW_BINARY_DIR) + "/daemon/tools/stereoflow-run";

struct Command {
  int exit_code;
  std::string output;
};

Command run(const std::string& args) {
  const std::string cmd = kRun + " " + args + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  char buf[512];
  while (p && fgets(buf, sizeof(buf), p)) out += buf;
  const int status = p ? pclose(p) : -1;
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, out};
}

class RunnerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("sf_runner_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    seq_ = dir_ / "seq";
    StereoCalibration c;
    c.image_size = {64, 48};
    c.K1 = c.K2 = {50, 0, 32, 0, 50, 24, 0, 0, 1};
    SequenceWriter w(seq_, c);
    cv::Mat img(48, 64, CV_8UC1, cv::Scalar(100));
    for (int i = 0; i < 5; ++i)
      w.add(img, img, 1000 + i * 16'666'667LL, 5000000 + i * 16'666'667LL);
  }
  void TearDown() override { fs::remove_all(dir_); }
  void rewrite(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

  fs::path dir_, seq_;
};

TEST_F(RunnerTest, CleanSequenceGivesOneRowPerLeftFrame) {
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  ASSERT_EQ(c.exit_code, 0) << c.output;
  const auto rows = read_results(dir_ / "out" / "results.csv");
  ASSERT_EQ(rows.size(), 5u);
  for (size_t i = 0; i < rows.size(); ++i) {
    EXPECT_EQ(rows[i].index, static_cast<int64_t>(i));
    EXPECT_EQ(rows[i].t_ns, 1000 + static_cast<int64_t>(i) * 16'666'667LL);
    EXPECT_FALSE(rows[i].flow) << "a static scene has no flow";
  }
}

TEST_F(RunnerTest, FollowsTheRecordedPairsUnlessPairingByTime) {
  RunOptions o;
  o.sequence = seq_;
  o.out = dir_ / "out";
  EXPECT_EQ(run_sequence(o).paired, 5u) << "by time every left frame has a right one 5 ms later";
  // What a loaded daemon recorded: it gave up on two left frames and paired the others as usual.
  const int64_t f = 16'666'667LL;
  rewrite(seq_ / "pairs.csv",
          "t_left_ns,t_right_ns\n" + std::to_string(1000) + "," + std::to_string(5000000) + "\n" +
              std::to_string(1000 + f) + ",\n" + std::to_string(1000 + 2 * f) + ",\n" +
              std::to_string(1000 + 3 * f) + "," + std::to_string(5000000 + 3 * f) + "\n");
  const RunStats followed = run_sequence(o);
  EXPECT_EQ(followed.results, 5u);
  EXPECT_EQ(followed.paired, 3u) << "two recorded unpaired; the last (no row) paired by time";
  o.pair_by_time = true;
  EXPECT_EQ(run_sequence(o).paired, 5u);

  rewrite(seq_ / "pairs.csv", "t_left_ns,t_right_ns\n2000,\n1000,\n");
  const Command c = run(seq_.string() + " --out " + (dir_ / "out2").string() + " -q");
  EXPECT_EQ(c.exit_code, 2) << c.output;
  EXPECT_NE(c.output.find("pairs.csv:3"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, UsesTheRecordingsConfigUnlessToldOtherwise) {
  // A daemon recording's SEQ/config.yaml is read by default: here a broken one, so that its
  // use shows in the exit code and the message.
  rewrite(seq_ / "config.yaml", "pipeline:\n  stereo:\n    row_stepp: 4\n");
  Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 2) << c.output;
  EXPECT_NE(c.output.find("config.yaml"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("row_step"), std::string::npos) << c.output;
  c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q --no-seq-config");
  EXPECT_EQ(c.exit_code, 0) << c.output;
  rewrite(dir_ / "mine.yaml", "pipeline:\n  stereo:\n    row_step: 4\n");
  c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q --config " +
          (dir_ / "mine.yaml").string());
  EXPECT_EQ(c.exit_code, 0) << c.output << "--config replaces SEQ/config.yaml";
  rewrite(seq_ / "config.yaml", "pipeline:\n  stereo:\n    row_step: 4\n");
  c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 0) << c.output;
  EXPECT_NE(c.output.find("config: SEQ/config.yaml"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, MissingSequenceDirectory) {
  const Command c = run((dir_ / "nope").string() + " --out " + (dir_ / "out").string());
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("nope"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, MissingImageNamesTheFile) {
  fs::remove(seq_ / "right" / "000002.png");
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("right/000002.png"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, ImageOfTheWrongSize) {
  cv::imwrite((seq_ / "left" / "000003.png").string(), cv::Mat(40, 64, CV_8UC1, cv::Scalar(0)));
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("000003.png"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("64x40"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, MalformedCsvLineNamesFileAndLine) {
  rewrite(seq_ / "frames.csv",
          "index,left,right,t_left_ns,t_right_ns\n0,left/000000.png,right/000000.png,1000,5000\n"
          "1,left/000001.png,right/000001.png,abc,6000\n");
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("frames.csv:3"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("t_left_ns"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, NonMonotonicTimestamps) {
  rewrite(seq_ / "frames.csv",
          "index,left,right,t_left_ns,t_right_ns\n0,left/000000.png,right/000000.png,2000,5000\n"
          "1,left/000001.png,right/000001.png,1000,6000\n");
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("frames.csv:3"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("increasing"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, MalformedCalibration) {
  rewrite(seq_ / "calib.yaml", "%YAML:1.0\n---\nimage_width: 64\nimage_height: 48\nK1: 3\n");
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("calib.yaml"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("K1"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, MalformedControlScriptNamesLineAndKey) {
  rewrite(seq_ / "control.yaml",
          "- t_ns: 0\n  set_roi:\n    cones: [{apex: [0, 0, 0.2], axis: [0, 0, -1], "
          "half_angle_deg: 95, "
          "length_m: 0.3}]\n");
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q");
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("control.yaml:3"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("half_angle_deg"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, UnknownConfigKeySuggestsTheRightOne) {
  rewrite(dir_ / "config.yaml", "pipeline:\n  stereo:\n    match_treshold: 20\n");
  const Command c = run(seq_.string() + " --out " + (dir_ / "out").string() + " -q --config " +
                        (dir_ / "config.yaml").string());
  EXPECT_EQ(c.exit_code, 2);
  EXPECT_NE(c.output.find("config.yaml:3"), std::string::npos) << c.output;
  EXPECT_NE(c.output.find("match_threshold"), std::string::npos) << c.output;
}

TEST_F(RunnerTest, LibraryThrowsInputErrorToo) {
  RunOptions o;
  o.sequence = dir_ / "missing";
  o.out = dir_ / "out";
  EXPECT_THROW(run_sequence(o), InputError);
}

}  // namespace
}  // namespace stereoflow
