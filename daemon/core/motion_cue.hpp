// The change cue of stereoflow's default flow detector: temporal change of the (slightly
// smoothed) image relative to the measured noise, after compensating global camera motion and
// exposure, with rejection of rigidly moving regions. See docs/algorithms/flow_detection.md.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/binary_morphology.hpp"
#include "daemon/core/seeded_components.hpp"
#include "daemon/core/state_archive.hpp"

namespace stereoflow {

/// Per-frame change detector of one camera.
///
/// For consecutive frames A, B (3x3 binomial smoothed) it estimates a global image translation
/// d (robust Gauss–Newton on a 1/4 and a 1/2 scale image) and an exposure gain g (ratio of the
/// inliers' mean brightness), forms the residual r = B − g·A(x − d) at full resolution (integer
/// part of d by indexing, sub-pixel part by a first-order Taylor term, no warp), and compares r²
/// with a noise variance σ²(x) = a + b·I + c·|∇I|² fitted robustly to this frame's residuals
/// (sensor read + shot noise + misregistration of edges). Pixels with |r| > k·σ are "changed".
///
/// Rigid rejection: on a grid of blocks it tests whether one small translation explains most of
/// the block's change energy (local gradient-based LK: explained = bᵀM⁻¹b / Σr²). Connected groups
/// of such blocks wider than rigid_min_extent_px across the falling direction are rigid objects
/// (a moving container, the robot) and their change, with a one-block ring (the outline; not
/// where a change no translation explains goes on beyond it: a stream below the spout), is
/// suppressed for rigid_hold_frames. Thin
/// groups along the falling direction (a stream whose edges wave) are kept, and so are
/// edge-dominated groups whose edges run along the falling direction (rigid_min_isotropy: a
/// whipping stream's sides; a rigid object's motion is determined in 2D by its texture).
class MotionCue {
 public:
  struct Params {
    /// Changed when |r| > change_sigma · σ(x). Relative to the measured noise, so it does not
    /// depend on the camera's noise level.
    float change_sigma = 4.0f;
    /// Hysteresis: changed pixels (the seeds) grow into 8-connected neighbours whose |r| exceeds
    /// grow_sigma · σ, so a faint 1 px stream with a few clearly changed pixels is kept whole;
    /// 0 disables growing (then the vertical open below cleans the mask).
    float grow_sigma = 2.5f;
    /// Grown components smaller than this are dropped (isolated noise), px.
    int min_component_px = 16;
    /// Without growing: vertical open (erode then dilate with a 1 x open_height column) of the
    /// change mask, removing isolated noise pixels (0 or 1: none).
    int open_height = 3;
    /// Estimate and compensate a global sub-pixel image translation between frames (vibration).
    bool compensate_motion = true;
    /// Estimate and compensate a global exposure gain (flicker).
    bool compensate_gain = true;
    /// Lower bound of σ in gray levels (8-bit quantisation of two smoothed frames).
    float noise_floor = 0.25f;
    /// Noise model samples: every n-th pixel of every n-th row.
    int noise_sample_step = 8;
    /// Reject rigidly moving regions (see the class comment).
    bool reject_rigid = true;
    /// Side of the rigidity test blocks, px.
    int rigid_block_px = 8;
    /// A block is rigidly moving when one translation explains at least this fraction of its
    /// change energy.
    float rigid_explained = 0.7f;
    /// ...and at least this fraction of its pixels changed.
    float rigid_min_changed = 0.15f;
    /// A group of rigid blocks is a rigid object when it is at least this wide across the
    /// falling direction, px.
    float rigid_min_extent_px = 24.0f;
    /// Frames a rigid object's blocks stay suppressed after they were last seen rigid.
    int rigid_hold_frames = 10;
    /// A group is a rigid object only if its motion is determined in 2D: λ2/λ1 of the group's
    /// summed structure tensor Σ∇∇ᵀ at least this (dimensionless, 0..1), or its dominant
    /// gradient more along the falling direction than across it (horizontal edges). An
    /// edge-dominated group whose edges run along the fall (λ2/λ1 below this) is what a stream's
    /// sides give when they whip sideways: there "one translation explains it" is only the edges'
    /// normal flow, true of any moving edge, so it is no evidence of a rigid object. A textured
    /// object (the shaken powder container measured 0.6–0.9, whichever way it moves) stays
    /// rejected; an untextured body with vertical edges moving sideways (the rendered arm
    /// measured 0.01–0.05) is mostly no longer rejected here (the image ROI and the planner's
    /// exclusion volumes keep the robot out). The tensor is the one the translation test
    /// itself solves with, over the group's blocks (static background in them counts: in front
    /// of a strongly textured background a stream stays rejected as before). 0.25: the
    /// along-edge motion is then more than 2x less well determined than the normal one
    /// (λ^-1/2); the powder stream's groups measured 0.06–0.31. 0: every wide group is a rigid
    /// object (the test before this parameter).
    float rigid_min_isotropy = 0.25f;
    /// Hold only the slices of a rigid group (one block deep along the fall) that are at least
    /// rigid_min_extent_px wide across it: a thin stream hanging from a moving container is not.
    bool rigid_slice_test = true;
    /// Sustained change: a steady stream changes a little at the same pixels frame after frame,
    /// noise does not. The normalised change z = r²/σ² (clamped at 16) is averaged over the
    /// last sustain_frames frames and a 1 x sustain_rows column; where that mean exceeds
    /// sustain_factor times the frame's mean z, the pixel becomes a seed like a strong change.
    /// It finds streams whose per-frame change is 1–2 σ (thin water, smooth liquids), which
    /// no per-frame threshold separates from noise. 0 or 1 frames: off.
    int sustain_frames = 6;
    /// Height of the column the sustained mean is taken over (streams fall roughly down the
    /// image), px.
    int sustain_rows = 11;
    /// Threshold of the sustained mean relative to the frame's mean normalised change (≈ 1
    /// when the noise model fits; the ratio keeps a mis-fitted model from flooding the mask).
    float sustain_factor = 2.0f;
    /// Sustained pixels count only in 8-connected groups of at least this many pixels: noise
    /// passes the mean test in small clusters (about one column), a stream in long runs.
    int sustain_min_component_px = 32;
    /// ...and reaching at least this far along the falling direction (down the image when no
    /// direction is set), px (0: no length test).
    /// Noise clusters are compact, about sustain_rows tall; a stream's groups are long. With
    /// this test the mean threshold can be lower (sustain_factor) for the same static-scene
    /// false-pixel rate.
    int sustain_min_length_px = 24;
  };

  /// Diagnostics of the last processed frame.
  struct Stats {
    cv::Vec2f shift_px{0, 0};                     ///< global translation A -> B, px
    float gain = 1.0f;                            ///< B ≈ gain·A(x − shift)
    float noise_a = 0, noise_b = 0, noise_c = 0;  ///< σ² = a + b·I + c·|∇I|² (gray levels²)
    int changed_pixels = 0;                       ///< before cleaning
    int rigid_blocks = 0;                         ///< blocks suppressed this frame
    int sustained_pixels = 0;                     ///< seeds added by the sustained-change test
    float mean_z = 0;  ///< the frame's mean normalised change r²/σ² (clamped)
  };

  MotionCue(cv::Size image_size, const Params& p);

  /// Feeds the next frame (CV_8UC1, image_size). Returns false for the first frame after
  /// construction or reset() (nothing to compare with). After a true return, strong() and
  /// weak(weak_sigma) masks describe the change between the previous frame and this one.
  bool process(const cv::Mat& gray, float weak_sigma);
  /// 255 where |r| > change_sigma·σ (before cleaning).
  const cv::Mat& strong() const { return strong_; }
  /// 255 where |r| > weak_sigma·σ, the weak_sigma of the last process() (0: all 255).
  const cv::Mat& weak() const { return weak_; }
  /// This frame and the previous one, 3x3-binomial smoothed, x16 (CV_16SC1): what the residual
  /// and the noise model (stats()) refer to.
  const cv::Mat& smoothed() const { return s_curr_; }
  const cv::Mat& smoothed_previous() const { return s_prev_; }
  /// The rigid-rejection grid: blocks of rigid_block_px, block_cols() x block_rows(), row-major;
  /// a block is suppressed while rigid_hold() > 0 there (all zero when reject_rigid is off).
  int block_cols() const { return bw_; }
  int block_rows() const { return bh_; }
  const std::vector<int>& rigid_hold() const { return bhold_; }
  /// Cleans a per-frame motion mask in place: hysteresis growth and small-component removal
  /// (or a vertical open), then zero in rigidly moving blocks
  /// and in the border that the global shift leaves uncompared.
  void clean(cv::Mat& mask);
  /// clean() of a copy of src into mask (mask is created; src may be strong()), without the copy.
  void clean(const cv::Mat& src, cv::Mat& mask);
  /// After clean(): clears the pixels of `mask` that only the sustained test added unless the
  /// sustained test also passes on the newest `frames` frames of the ring alone (the same
  /// 1 x sustain_rows column and threshold): there the change is still going on; elsewhere
  /// it is the trace of something that changed the pixels earlier in the ring (a stream that
  /// moved sideways). frames <= 0 clears them all; frames >= sustain_frames changes nothing.
  /// Cost: running column sums over the rows that hold such pixels.
  void drop_stale_sustained(cv::Mat& mask, int frames);

  /// The image direction of falling (need not be unit); zero disables direction use.
  void set_gravity_direction_px(cv::Vec2f down);
  void set_params(const Params& p);
  void reset();
  const Params& params() const { return params_; }
  const Stats& stats() const { return stats_; }
  /// The temporal state (every buffer that carries history from frame to frame), for a
  /// recording's replay to start where this instance is (FlowMask::save_state). The loading
  /// instance must have the same image size and parameters.
  void save_state(StateWriter& w) const { const_cast<MotionCue*>(this)->state_io(w); }
  void save_state(StateSizer& w) const { const_cast<MotionCue*>(this)->state_io(w); }
  void load_state(StateReader& r) { state_io(r); }

 private:
  struct Level {
    cv::Mat a, b;  // CV_32FC1 previous / current at this scale
  };
  void smooth(const cv::Mat& gray, cv::Mat& out16);
  void build_pyramid(const cv::Mat& gray);
  void estimate_global();
  void refine_level(const cv::Mat& a, const cv::Mat& b, double scale, int iterations,
                    int first_trimmed, cv::Mat& warp, cv::Mat& err);
  void fit_noise();
  void residual_pass(float weak_sigma);
  void decide_rigid();
  // Whether the rigidity test reads block b: enough of it changed (its sums 5 and 6 are set).
  bool block_tested(int b) const;
  bool change_goes_on(int bx, int by, int qx, int qy) const;
  void grow_components(const cv::Mat& seeds, cv::Mat& mask);
  void sustained_pass();
  void clear_sustain();  // empties the sustained-change ring
  template <typename Archive>
  void state_io(Archive& a);

  cv::Size size_;
  Params params_;
  cv::Vec2f down_{0, 1};
  cv::Vec2f along_{0, 1};  // down_ as a unit vector, (0, 1) when zero (sustained groups)
  bool have_prev_ = false;
  Stats stats_;

  cv::Mat s_prev_, s_curr_;                                          // CV_16SC1 smoothed x16
  cv::Mat half_prev_, half_curr_, quarter_prev_, quarter_curr_;      // CV_32FC1
  cv::Mat warp_q_, err_q_, warp_h_, err_h_, blur_tmp_, blur_tmp_q_;  // small-scale work images
  cv::Mat strong_, weak_, grow_;
  bool weak_all_set_ = false;  // weak_ is all 255 (the last weak_sigma was 0)
  // Sustained change: z quantised x16 per frame (a ring), its running sum over the ring.
  static constexpr int kMaxSustain = 16;
  cv::Mat zring_[kMaxSustain];
  cv::Mat zsum_;  // CV_16UC1
  cv::Mat sust_;  // CV_8UC1 sustained-test mask; after clean(): the pixels it added
  int sust_y0_ = 0, sust_y1_ = -1;            // rows of those pixels (after clean())
  int sust_kept_y0_ = 0, sust_kept_y1_ = -1;  // rows of the kept sustained groups (sustained_pass
                                              // sets them before clean() reads them)
  std::vector<uint8_t> zrow_;
  std::vector<uint32_t> zcol_;
  int zframes_ = 0;         // frames in the ring (<= sustain_frames)
  bool have_sust_ = false;  // sust_ holds this frame's kept sustained groups
  int zslot_ = 0;
  uint64_t ztotal_ = 0;  // Σ z x16 over this frame
  std::vector<uint16_t> row16_;
  std::vector<float> rrow_, racc_;  // column sums: residual pass, shift estimate
  std::vector<int> hist_;

  // Global model at full resolution.
  double dx_ = 0, dy_ = 0, gain_ = 1;
  int margin_ = 2;
  // Noise model σ² = a + b I + c G.
  double na_ = 0, nb_ = 0, nc_ = 0;
  bool have_noise_ = false;
  std::vector<float> samp_q_, samp_i_, samp_g_;

  // Rigidity blocks.
  int bw_ = 0, bh_ = 0;
  std::vector<double> bsum_;  // kAcc sums per block (0..4 only on tested blocks)
  std::vector<int> bchanged_;
  std::vector<uint8_t> bcand_;
  std::vector<int> bhold_;
  std::vector<int> blabel_, bstack_;
  std::vector<float> slice_lo_, slice_hi_;  // a group's across-fall extent per along-fall slice
  BinaryMorphology morph_;
  SeededComponents components_;  // hysteresis growth and the sustained groups
};

}  // namespace stereoflow
