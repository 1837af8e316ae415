// OUT/results.csv of the offline runner (docs/formats.md, "Results directory").
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// One row of results.csv: one per left frame, world frame, metres.
struct ResultRow {
  int64_t index = 0;
  int64_t t_ns = 0;
  bool flow = false;
  int n_points = 0;
  cv::Vec3d avg{0, 0, 0};  ///< meaningful when flow
};

/// Reads results.csv. Throws InputError naming the file and line.
std::vector<ResultRow> read_results(const std::filesystem::path& path);

/// Writes results.csv rows incrementally (flushed per row so a cut run is still readable).
class ResultsWriter {
 public:
  explicit ResultsWriter(const std::filesystem::path& path);
  ~ResultsWriter();
  ResultsWriter(const ResultsWriter&) = delete;
  ResultsWriter& operator=(const ResultsWriter&) = delete;
  void add(const ResultRow& row);

 private:
  std::FILE* f_ = nullptr;
};

}  // namespace stereoflow
