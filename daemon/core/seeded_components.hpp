// Seeded connected-component filter on binary masks: the change cue's hysteresis growth and its
// sustained-change size filter (docs/algorithms/flow_detection.md). Run-length labelling instead
// of a per-pixel flood fill: the result is the same set of pixels, at a cost that grows with the
// number of runs rather than of set pixels; with separate seeds only the runs a seed's walk
// reaches are formed.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

namespace stereoflow {

/// Keeps the 8-connected components of (seed ∪ grow) that contain at least one seed pixel and
/// have at least min_px pixels. Masks are CV_8UC1, any non-zero pixel is set. Buffers grow on the
/// first call for a size and are reused after that (no allocation per frame). Not thread-safe:
/// one instance per thread.
/// Optional shape tests of SeededComponents::filter: a kept component must reach at least
/// `length` px along the unit direction (dx, dy) (its projections' max − min + 1) and at most
/// `max_across` px across it, along (−dy, dx). length <= 0 / max_across <= 0: no test.
struct ComponentMinExtent {
  float dx = 0.f, dy = 1.f, length = 0.f;
  float max_across = 0.f;
};

class SeededComponents {
 public:
  using MinExtent = ComponentMinExtent;
  /// dst = 255 on the kept components, 0 elsewhere (dst is created with seed's size). dst may be
  /// seed or grow (in place), and grow may be seed (then every component is seeded and this is a
  /// plain size filter).
  void filter(const cv::Mat& seed, const cv::Mat& grow, int min_px, cv::Mat& dst,
              MinExtent min_extent = {});
  /// Sizes the buffers for masks of `size` (filter does it on its first call; doing it up front
  /// keeps that first call from allocating).
  void reserve(cv::Size size);
  /// The first and last row of dst that the last filter() set (first > last when it kept
  /// nothing): dst is zero outside them.
  int kept_first_row() const { return kept_y0_; }
  int kept_last_row() const { return kept_y1_; }

 private:
  // Separate seeds: the walk from the seed pixels over bit planes (only reached runs are formed).
  void filter_from_seeds(const cv::Mat& seed, const cv::Mat& grow, int min_px, cv::Mat& dst,
                         const MinExtent& min_extent);
  // Rows as bit words (64 pixels a word, one zero sentinel word).
  std::vector<uint64_t> set_bits_;
  // Separate seeds: the whole mask's (seed ∪ grow) pixels not yet walked, and the seed pixels,
  // as bit rows of words + 1 words.
  std::vector<uint64_t> rest_bits_, seed_plane_;
  // Runs [x0, x1) of set pixels (all seeded: in row order), their row; row_start_[y] is row y's
  // first run (all seeded).
  std::vector<uint16_t> x0_, x1_;
  std::vector<int> row_of_, row_start_;
  // All seeded, per run: the first run of the row above / below that ends at or after its start.
  std::vector<int> up_, down_;
  // The walk: its queue, and per run visited-kept marks (all seeded).
  std::vector<int> queue_;
  std::vector<uint8_t> mark_;
  int words_ = 0;
  int kept_y0_ = 0, kept_y1_ = -1;
};

}  // namespace stereoflow
