// The sequence directory of docs/formats.md: calib.yaml, frames.csv, left/, right/, optional truth.
#pragma once

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/stereo_calibration.hpp"

namespace stereoflow {

/// One row of frames.csv. Paths are relative to the sequence directory.
struct SequenceFrame {
  int64_t index = 0;
  std::string left, right;
  int64_t t_left_ns = 0, t_right_ns = 0;
};

/// A sequence directory opened for reading: calibration and frame list, validated.
struct Sequence {
  std::filesystem::path dir;
  StereoCalibration calib;
  std::vector<SequenceFrame> frames;
};

/// Opens SEQ: loads calib.yaml and frames.csv and checks that timestamps of each camera
/// increase strictly and indices increase. A last frames.csv line without its newline is a row
/// cut short (the writer was killed) and is not read. Image files are checked when read.
/// Throws InputError naming the file and line.
Sequence open_sequence(const std::filesystem::path& dir);

/// Reads an image as 8-bit gray (color is converted) into `out`, reusing its buffer.
/// Throws InputError when the file is missing or unreadable, or when `expected` is non-empty
/// and the size differs.
void read_gray(const std::filesystem::path& path, cv::Mat& out, cv::Size expected = {});

/// One row of truth.csv (world frame, metres).
struct TruthRow {
  int64_t index = 0;
  int64_t t_ns = 0;
  bool flow = false;
  cv::Vec3d avg{0, 0, 0};  ///< meaningful when flow
  int n_visible = 0;
};

/// Reads SEQ/truth.csv. Throws InputError.
std::vector<TruthRow> read_truth(const std::filesystem::path& path);

/// Reads one x,y,z CSV file of points (truth_points/NNNNNN.csv or OUT/points/NNNNNN.csv).
std::vector<cv::Point3f> read_points_csv(const std::filesystem::path& path);
/// Writes an x,y,z CSV file of points.
void write_points_csv(const std::filesystem::path& path, const std::vector<cv::Point3f>& points);

/// Writes a sequence directory frame by frame (scene writer, recorder). Images go to
/// left/NNNNNN.<ext> and right/NNNNNN.<ext>; frames.csv is flushed every frame so a recording
/// cut short is still readable.
class SequenceWriter {
 public:
  /// Creates `dir` (and left/, right/) and writes calib.yaml. `ext` is "png" or "jpg".
  SequenceWriter(const std::filesystem::path& dir, const StereoCalibration& calib,
                 std::string ext = "png");
  /// Appends a pair. Returns the index given to it. Throws InputError naming the file when
  /// an image or the frames.csv row cannot be written whole (e.g. the disk is full).
  int64_t add(const cv::Mat& left, const cv::Mat& right, int64_t t_left_ns, int64_t t_right_ns);
  const std::filesystem::path& dir() const { return dir_; }
  /// Bytes of the images and frames.csv rows written so far.
  uint64_t bytes_written() const { return bytes_; }

 private:
  void write_image(const std::string& rel, const cv::Mat& image);

  std::filesystem::path dir_;
  std::string ext_;
  std::ofstream frames_;
  int64_t next_ = 0;
  uint64_t bytes_ = 0;
  uint64_t csv_bytes_ = 0;      // frames.csv's length up to its last whole row
  std::vector<uchar> encoded_;  // reused
};

/// SEQ/state/left.bin and right.bin (optional; the daemon's recordings): each camera's flow
/// detector state at the recording's first frame (FlowMask::save_state).
std::filesystem::path flow_state_path(const std::filesystem::path& seq, int side);
/// Writes / reads such a file's bytes whole (written to PATH.part and renamed: a writer killed
/// mid-way leaves no partial file). Throw InputError naming the file.
void write_bytes(const std::filesystem::path& path, const std::vector<uint8_t>& bytes);
std::vector<uint8_t> read_bytes(const std::filesystem::path& path);

/// Writes truth.csv rows (scene writer).
void write_truth(const std::filesystem::path& path, const std::vector<TruthRow>& rows);

}  // namespace stereoflow
