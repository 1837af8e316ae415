// Flow stereo (paper II.B): one disparity per epipolar row block, found by correlating the two
// cameras' flow images, then the sparse matching points around that disparity.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/flow_image.hpp"
#include "daemon/core/rectification.hpp"
#include "daemon/core/stereo_match.hpp"

namespace stereoflow {

/// Matches the left and right flow images of a rectified pair row block by row block.
///
/// For each block of `row_step` rows the correlation I_corr(d) = #{u : L(u) > 0 and R(u-d) > 0}
/// (paper) or sum_u min(L(u), R(u-d)) (weighted option) is computed for every d in
/// [d_min, d_max]; d* = argmax, rejected when fewer than `match_threshold` pixels overlap at d*.
/// The matching points are every u of the block's sample row with L(u) > exist and
/// R(u - d*) > exist. Rows are bit-packed once, so a disparity costs a shift, an AND and a
/// popcount per active 64-pixel word. Buffers are reused: `process` allocates nothing after the
/// first call. Not reentrant (the workspace is shared by the calls): one instance per thread.
/// Defaults were chosen by measurement (docs/algorithms/flow_stereo.md); the paper's variant is
/// correlation = kBinary, sum_block_rows = false, subpixel = false.
class FlowStereo {
 public:
  /// How I_corr(d) is computed.
  enum class Correlation : uint8_t {
    kBinary,       ///< paper: count of u where both flow images are > 0
    kMinWeighted,  ///< sum over u of min(L(u), R(u-d)) of the 8-bit flow images
  };
  /// How equal correlation maxima are resolved (the binary correlation of two bands of different
  /// widths is a trapezoid whose whole plateau is maximal).
  enum class TieBreak : uint8_t {
    kPlateauCentre,  ///< centre of the first run of maximal values (smallest |d| first)
    kFirst,          ///< smallest |d| of the maxima (the farthest depth)
  };
  /// Sub-pixel model fitted through d* and its two neighbours.
  enum class SubpixelFit : uint8_t {
    kParabola,     ///< vertex of the parabola through the three values
    kEquiangular,  ///< intersection of two lines of equal and opposite slope (V-shaped peaks)
  };

  /// edge_refine: what a run gets when no edge of it counts (a low-contrast outline).
  enum class EdgeUnmatched : uint8_t {
    kBlockDisparity,  ///< the block's d* from the flow images
    kBlockMedian,     ///< the median of the block's edge-refined runs (d* when there are none)
    kDrop,            ///< no point
    kDropIsolated,  ///< no point unless a refined run lies within edge_support_rows rows (then d*)
  };

  struct Params {
    /// Rows per block; one disparity per block (paper: every 10th row).
    int row_step = 10;
    /// Minimum number of overlapping pixels at d* (paper i_th_match = 16).
    int match_threshold = 16;
    /// A pixel "exists" for the matching points when I_ff > this (paper 0.08, on [0, 1]).
    float exist_threshold = 0.08f;
    /// Working depth range (m) along the rectified optical axis; gives [d_min, d_max] through the
    /// calibration (d = f B / z). Limits the search and excludes d = 0 (points at infinity).
    double min_depth_m = 0.15;
    double max_depth_m = 1.5;
    /// Explicit disparity range (px, magnitudes) overriding the depth range when >= 0.
    int d_min_px = -1;
    int d_max_px = -1;
    /// Sum the correlation over all rows of the block instead of the paper's single sample row:
    /// rescues thin or broken streams that no single row matches `match_threshold` times.
    bool sum_block_rows = true;
    /// Refine d* to sub-pixel with `subpixel_fit`; matches then carry the refined disparity.
    bool subpixel = true;
    SubpixelFit subpixel_fit = SubpixelFit::kEquiangular;
    Correlation correlation = Correlation::kMinWeighted;
    TieBreak tie_break = TieBreak::kPlateauCentre;
    /// Find d* on the (temporally OR'd) flow images but take the matching points from
    /// FlowImage::recent of both cameras (this frame's motion only), so that the points do not
    /// inherit the temporal smear. Falls back to the flow images when either `recent` is empty.
    bool positions_from_recent = true;
    /// With positions_from_recent: require `recent` in both cameras (true) or only in the left
    /// one, the right side then needing I_ff > exist as usual (false). The 3D point is (u, d*),
    /// so only the left u carries position; the right check is an existence test, and the two
    /// unsynchronized cameras' single-frame masks rarely overlap on thin streams.
    bool recent_both = false;
    /// With positions_from_recent: a block whose `recent` pixels give no point falls back to the
    /// flow images' points, so sparse single-frame masks do not cost detections.
    bool recent_fallback = true;
    /// Emit matching points on every row of the block (at the block's d*) instead of only on the
    /// sample row; ten times more points, same disparity per block.
    bool points_all_block_rows = true;
    /// One point at the centre of each run of consecutive matching pixels on a row, instead of
    /// one per pixel: a stream's point is then on its axis, not spread over its width (and over
    /// the dilation of the flow images where a block falls back to them).
    bool points_at_run_centres = true;
    /// With points_at_run_centres: refine each run's disparity on the stream's outline in the
    /// rectified gray images (FlowImage::gray of both cameras; skipped when either is empty).
    /// The flow images are binary masks on the pixel grid, smoothed only vertically, so a
    /// vertical stream's edges in them are quantized to whole pixels; the gray images carry
    /// the edges at sub-pixel precision. Each end of the run is searched for the strongest
    /// horizontal gradient within `edge_search_px` (summed over the row and its two
    /// neighbours, parabola vertex) in the first image and, with the same polarity, around
    /// the shifted position in the second; an edge counts when both gradients reach
    /// `edge_min_gradient` and neither is more than twice the other. The run's disparity is
    /// the mean of the counted edges' disparities, or d* when none counts, when two disagree
    /// by more than 1 px, or when the result is more than `edge_max_step_px` from d*. Only
    /// outlines are used, not the texture inside the stream: the cameras are unsynchronized
    /// and the stream's texture moves between their exposures, its outline barely.
    bool edge_refine = true;
    int edge_search_px = 2;
    /// Gray levels: the central difference I(u+1) - I(u-1) summed over 3 rows.
    int edge_min_gradient = 24;
    float edge_max_step_px = 1.5f;
    /// With edge_refine: the disparity of a run on which no edge counts.
    EdgeUnmatched edge_unmatched = EdgeUnmatched::kBlockDisparity;
    /// kDropIsolated: rows (of the whole frame) within which a refined run keeps an unrefined one.
    int edge_support_rows = 10;
    /// With edge_refine: bring each right-image edge to the left capture time. The cameras are
    /// not synchronized, so an outline moving sideways at u' px/s sits u'·(t_right - t_left)
    /// px off in the right frame and the disparity is off by as much. Each right edge is found
    /// again in the right camera's previous frame (FlowImage::prev_gray: same polarity, within
    /// skew_track_px, of comparable strength); its velocity moves it to t_left. Off, or without
    /// the previous frame (or one more than kSkewMaxIntervalNs older), the edge is used as seen.
    /// Off by default: see docs/algorithms/flow_stereo.md step 7.
    bool skew_compensation = false;
    int skew_track_px = 4;
    /// With an image ROI: a row's run of position pixels that reaches into the ROI is taken
    /// whole, also where it extends beyond the ROI's edge, instead of being cut there. The ROI
    /// says which motion belongs to the stream; where the stream crosses the ROI's edge (a
    /// stream whipping out of the planner's upright cone), a cut run puts the point between
    /// the stream's centre and the edge. d* is still found inside the ROI only. The 3D ROI
    /// (roi_filter_points) still applies to the points. Paper: false (the ROI cuts).
    bool roi_whole_runs = true;
  };

  /// Throws InputError (where "flow_stereo.<field>") for invalid parameters, an empty
  /// disparity range or a vertical rig.
  FlowStereo(const Rectifier& rect, const Params& p);
  /// skew_compensation uses the right camera's previous frame only when it is at most this much
  /// older than the right frame (a dropped frame or two at 60 FPS).
  static constexpr int64_t kSkewMaxIntervalNs = 50'000'000;
  FlowStereo(const FlowStereo&) = delete;
  FlowStereo& operator=(const FlowStereo&) = delete;

  /// Matches `left` against `right` (both rectified, CV_8UC1, the rectifier's size).
  /// roi_left / roi_right: CV_8UC1 masks of the rectified images (non-zero = inside) or empty for
  /// the whole image. `out` is cleared and filled, ordered by row then u; its capacity is
  /// reserved on the first call so it never grows afterwards. Throws InputError on images of the
  /// wrong size or type.
  void process(const FlowImage& left, const FlowImage& right, const cv::Mat& roi_left,
               const cv::Mat& roi_right, StereoMatches& out);

  /// Replaces the parameters (validated as in the constructor).
  void set_params(const Params& p);
  const Params& params() const { return params_; }

  /// Disparity search range in pixels (magnitudes), derived from the parameters.
  int d_min_px() const { return d_lo_; }
  int d_max_px() const { return d_hi_; }
  /// Number of row blocks whose d* passed the match threshold in the last `process`.
  int matched_blocks() const { return matched_blocks_; }
  /// d* of each row block in the last `process` (u_left - u_right, px; NaN when rejected).
  const std::vector<float>& block_disparity() const { return block_disparity_; }

 private:
  void configure();
  void pack_row(const uint8_t* img, const uint8_t* roi, int threshold, uint64_t* bits) const;
  /// seed := the runs of consecutive set bits of `full` that hold a bit of seed (seed ⊆ full).
  static void whole_runs(const uint64_t* full, uint64_t* seed, int words);
  void correlate_binary_row(int v, const cv::Mat& L, const cv::Mat& R, const cv::Mat& roiL,
                            const cv::Mat& roiR);
  void correlate_weighted_row(int v, const cv::Mat& L, const cv::Mat& R, const cv::Mat& roiL,
                              const cv::Mat& roiR);
  bool pick_disparity(float& d_star) const;
  /// Whether rows [v0, v1) of a `recent` mask hold a kVacatedMotion pixel.
  bool has_vacated_motion(const cv::Mat& recent, int v0, int v1) const;
  void emit_matches(int v, float d_star, const cv::Mat& L, int threshold_l, const cv::Mat& R,
                    int threshold_r, const cv::Mat& roiL, const cv::Mat& roiR, StereoMatches& out);
  /// edge_refine: the disparity magnitude of the run [first, last] (image A's pixels) on row
  /// v, whose pixels pair with image B's at -k; NaN when no edge counts.
  float refine_run(int v, int first, int last, int k, float k_star) const;
  /// kBlockMedian: gives the block's matches from index `from` on that carry NaN (no edge)
  /// the median disparity of the others, or d* when all are NaN.
  void fill_unmatched(StereoMatches& out, size_t from, float d_star);
  /// kDropIsolated: removes the unrefined matches further than edge_support_rows from any
  /// refined one.
  void drop_isolated(StereoMatches& out);

  const Rectifier& rect_;
  Params params_;
  cv::Size size_;
  int sign_ = 1;  // +1 when points in front have u_left > u_right
  int d_lo_ = 1, d_hi_ = 1;
  int k_lo_ = 0, k_hi_ = 0;  // evaluated magnitudes: [d_lo - 1, d_hi + 1] clipped to the image
  int words_ = 0;
  int exist_u8_ = 20;
  int matched_blocks_ = 0;
  // The gray images of the current `process` (A/B as in the correlation); empty when
  // edge_refine is off or either image is missing.
  const cv::Mat* gray_a_ = nullptr;
  const cv::Mat* gray_b_ = nullptr;
  // skew_compensation: the right camera's previous frame (nullptr: no compensation), the right
  // frame's age behind it and the time from the right capture to the left one (s).
  const cv::Mat* prev_right_ = nullptr;
  double prev_dt_s_ = 0, to_left_s_ = 0;
  // Workspace, sized in configure().
  std::vector<uint64_t> bits_a_, bits_b_;
  std::vector<uint64_t> bits_full_;  // roi_whole_runs: a row's bits without the ROI
  std::vector<uint8_t> row_a_, row_b_;
  std::vector<int> score_, count_;
  std::vector<float> block_disparity_;
  std::vector<float> refined_;    // edge-refined disparities of one block (kBlockMedian)
  std::vector<uint8_t> support_;  // per match of the frame: its run was edge-refined
  std::vector<int> row_near_;     // per row: distance to the nearest row with a refined run
};

}  // namespace stereoflow
