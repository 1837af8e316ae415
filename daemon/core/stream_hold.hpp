// The still-stream hold of the default flow detector: a stream that stops changing (a smooth,
// steady pour from a container held still) stays detected where it was last seen appearing,
// until the change cue sees it go. See docs/algorithms/flow_detection.md.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/core/flow_image.hpp"
#include "daemon/core/seeded_components.hpp"
#include "daemon/core/state_archive.hpp"

namespace stereoflow {

/// Per-camera memory of where a stream is although nothing changes there.
///
/// Every motion cue sees change, and a smooth laminar stream from a container held still does
/// not change: it looks like part of the scene. What tells it apart is its history: it
/// appeared, and it has not gone. The hold keeps a background image B, exposure-normalised,
/// renewed every background_frames frames (an epoch) with the epoch's mean at the pixels that
/// nothing disturbed during the whole epoch (no motion, not held, outside the flow
/// region): B never learns a stream that hangs still, nor one that arrived unseen and was seen
/// within an epoch. And it keeps a set H of held pixels, with z = min((I_t − B)² / σ², 16) the
/// normalised difference from B:
/// - a pixel of this frame's motion mask (optionally only in stream-like components, see the
///   seed_* parameters) joins H when its change moved it away
///   from the background (|I_t − B| > |I_t−1 − B|) and z > foreground_sigma²: the stream
///   arrived there;
/// - a held pixel keeps a running mean of z over about evidence_frames frames and leaves H
///   when that mean falls below background_sigma²: it looks like the background again (the
///   end of a pour, a pause, the stream swinging aside). One noisy frame does not drop a faint
///   stream; a vacated pixel (z about 1) goes within a few frames;
/// - a held pixel that changed most of the way back to the background in one frame
///   (|I_t − B| < leave_ratio · |I_t−1 − B|, from clearly foreground to background-like)
///   leaves at once;
/// - nothing is held in or next to a block the change cue found rigidly moving;
/// - a held pixel without motion for max_still_frames goes (a safety bound);
/// - fewer than min_held_px held pixels: the hold ends.
/// The direction test compares two consecutive frames against the same background, so their
/// common misregistration against B cancels; σ² is the change cue's noise model of this frame,
/// its edge term at least shift_tolerance_px² · |∇B|² (B was taken at another moment of the
/// camera's vibration). Held pixels are added to the motion mask on rows where the cue sees
/// nothing near them (fill_gap_px), so a stream that hangs still keeps its flow image and its
/// points, and a moving one keeps the cue's newer positions.
class StreamHold {
 public:
  struct Params {
    /// Hold still streams (off: the motion mask passes through unchanged, and the hold's
    /// buffers are not allocated). On by default, since its cost came near the
    /// StereoUpdate budget (docs/benchmarks.md); the paper preset keeps it off.
    bool enabled = true;
    /// A seed pixel must differ from the background by more than this many noise sigmas.
    float foreground_sigma = 2.0f;
    /// A held pixel whose running mean of z falls below this² is released (noise sigmas).
    float background_sigma = 1.5f;
    /// Frames the running mean of a held pixel's z spans (its weight is 1 / evidence_frames).
    int evidence_frames = 5;
    /// A changed pixel now closer to the background than this fraction of its distance in the
    /// previous frame is released at once.
    float leave_ratio = 0.5f;
    /// Misregistration between the background and this frame that still counts as background
    /// (the camera's vibration), px: σ gets shift_tolerance_px² · |∇B|² (at least the noise
    /// model's own edge term).
    float shift_tolerance_px = 0.5f;
    /// Length of a background epoch, frames (see the class comment).
    int background_frames = 30;
    /// Optional shape test of the seeds (all three 0 / 1: off, the default): seeds come from
    /// components of motion ∪ recent motion ∪ H of at least seed_min_px pixels...
    int seed_min_px = 1;
    /// ...reaching at least this far along the falling direction, px...
    int seed_min_length_px = 0;
    /// ...and at most this wide across it, px. Measured on the scenes, the test (32 px, 24 px
    /// long, 24 px wide) cost the faint dish stream most of its hold (dish recall 0.929 vs
    /// 1.000 without) and changed nothing elsewhere.
    int seed_max_width_px = 0;
    /// A held pixel where no motion was seen for this many frames is released (10 s at 60
    /// FPS): a bound on what a misjudged change (a stream that vanished while B had learnt it)
    /// can keep.
    int max_still_frames = 600;
    /// Held pixels are added to the motion mask only farther than this (px, on the same row)
    /// from this frame's own motion: where the cue sees the stream, its positions are newer.
    int fill_gap_px = 8;
    /// Fewer held pixels than this end the hold.
    int min_held_px = 16;
    /// Mark the motion pixels of this frame that show the background now (see
    /// mark_vacated()), so that no point position is taken where something has just left:
    /// the trail a falling blob or particle cloud leaves in the change cues (the change as it
    /// leaves a pixel, the sustained cue's memory). Needs the background, i.e. `enabled`.
    bool mark_vacated = true;
    /// With mark_vacated: a pixel is vacated only when its previous frame clearly differed
    /// from the background (by more than foreground_sigma), i.e. where this frame's change is
    /// something leaving it. A faint transparent stream (water, a thin tinted liquid) is close
    /// to the background in every frame while its glints and ripples keep changing it: without
    /// this it was marked vacated along its whole length and lost its points (measured on the
    /// scene family's tuning members, docs/algorithms/flow_detection.md step 9). false: every
    /// background-like motion pixel is vacated (the rule before).
    bool vacated_seen_leaving = true;
    /// The camera moved (a wrist camera): when a leaky sum of the global image shifts (factor
    /// 0.95 a frame: a pan of v px a frame settles at 20 v, a quick 10 px move peaks at 8 px)
    /// exceeds this (px), the hold starts afresh. The background is then no longer where the
    /// scene is, and held pixels would stay where the stream was in the image (measured: a
    /// still stream held, a 10 px pan, and the old column stayed held 1 s later). On the
    /// rendered scenes, vibration and the estimate's errors keep the sum within 4 px. 0: never.
    float camera_move_px = 6.0f;
  };

  /// The change cue's rigidly moving blocks (MotionCue::rigid_hold()): a held pixel in or next
  /// to one is released and none is seeded there — a container or an arm that moves past a
  /// stream changes its background, and the hold must not keep the container.
  struct RigidBlocks {
    const std::vector<int>* hold = nullptr;  ///< per block, > 0 = suppressed; null: none
    int cols = 0, rows = 0, block_px = 8;
  };

  StreamHold(cv::Size image_size, const Params& p);

  /// One frame. smooth_curr / smooth_prev: this and the previous frame, 3x3-binomial smoothed
  /// x16 (CV_16SC1, MotionCue::smoothed()); noise σ² = noise_a + noise_b·I + noise_c·|∇I|²
  /// (gray levels, the change cue's model of this frame); gain: exposure of this frame over
  /// the previous (1 when not estimated); shift: the global image translation from the previous
  /// frame to this one (MotionCue::Stats::shift_px); region: the previous frame's flow
  /// region (CV_8UC1, non-zero inside), where the background is not refreshed; recent: the
  /// previous frame's temporal OR of motion masks (CV_8UC1), joined with this frame's motion
  /// and the held pixels for the seeds' shape test; down: unit
  /// falling direction.
  /// motion (CV_8UC1 0/255) is this frame's motion mask, to which the held pixels are added.
  void process(const cv::Mat& smooth_curr, const cv::Mat& smooth_prev, float noise_a, float noise_b,
               float noise_c, float gain, cv::Vec2f shift, const cv::Mat& region,
               const cv::Mat& recent, cv::Vec2f down, const RigidBlocks& rigid, cv::Mat& motion);
  /// After process(): sets the pixels of `motion` (the frame's motion mask as the chain read
  /// it, 0/255) that show the background now to kVacatedMotion (1). A motion pixel that is not
  /// held shows the background when its z is below background_sigma²; the label is then the
  /// majority over the motion pixels of its 3x3 window (a tie stays motion), so one pixel's
  /// noise decides neither way: a faint transparent stream whose pixels dip to background-like
  /// here and there stays motion, a blob's trail goes. Nothing happens when the hold or
  /// mark_vacated is off, or before the background exists.
  void mark_vacated(cv::Mat& motion);
  /// Forgets the background and the held pixels (the next frame is a first frame).
  void reset();
  void set_params(const Params& p);
  const Params& params() const { return params_; }
  /// Pixels held after the last process() (diagnostics).
  int held_pixels() const { return held_count_; }
  /// Times the hold started afresh because the camera moved (camera_move_px).
  uint64_t camera_moves() const { return camera_moves_; }
  /// The held pixels (CV_8UC1 0/255) after the last process().
  const cv::Mat& held() const { return held_; }

  /// The temporal state (background, epoch, held set and its counters), for a recording's
  /// replay (FlowMask::save_state).
  void save_state(StateWriter& w) const { const_cast<StreamHold*>(this)->state_io(w); }
  void save_state(StateSizer& w) const { const_cast<StreamHold*>(this)->state_io(w); }
  void load_state(StateReader& r);

  static void validate(const Params& p);

 private:
  // The epoch's sum and, at its end, the new background (disturbed_ is updated by process()).
  bool sample_frame() const;  // this frame joins the background's mean
  void track_background(bool sampled);
  void start_epoch();
  // The per-pixel buffers (~5 MB at 640x480) exist only once the hold has been enabled.
  void allocate();
  template <typename Archive>
  void state_io(Archive& a);

  cv::Size size_;
  Params params_;
  cv::Mat background_;  // CV_32FC1, gray level / cumulative gain
  cv::Mat bg_frames_;   // CV_8UC1 frames B averages at the pixel (255: a whole epoch)
  cv::Mat held_;        // CV_8UC1 0/255
  cv::Mat vacated_;     // CV_8UC1 1 where this frame's motion has z < background_sigma²
  std::vector<uint8_t> vacated_rows_;   // per row: vacated_ holds a 1 there
  std::vector<int> vac_lo_, vac_hi_;    // per row: the columns [lo, hi) of its vacated chunks
  std::vector<uint8_t> mark_rows_;      // two rows of mark_vacated()'s results, written a row late
  bool vacated_valid_ = false;          // vacated_ belongs to the last process()
  std::vector<uint8_t> row_held_;       // per row: it may hold a pixel (0: it holds none)...
  std::vector<int> held_lo_, held_hi_;  // ...within the columns [lo, hi) (after this frame)
  std::vector<uint8_t> zero_row_;       // w zeros: the held row the scan reads where none is held
  std::vector<int> chunk_block_;        // per chunk of 8: the rigid block columns of its ends,
  int chunk_block_px_ = 0, chunk_block_cols_ = 0;  // for blocks of this size, this many columns
  std::vector<uint8_t> motion_row_;    // scratch of the fill: a row's motion before it...
  std::vector<uint8_t> chunk_motion_;  // ...and which of its chunks of 8 hold motion
  std::vector<uint8_t> near_rigid_;    // per rigid block: it or a neighbour is suppressed
  cv::Mat sum_;                        // CV_32FC1 sum of this epoch's normalised frames
  cv::Mat disturbed_;                  // CV_8UC1 pixels disturbed during this epoch
  int epoch_frame_ = 0;
  int sum_frames_ = 0;       // frames summed into sum_ this epoch
  bool first_epoch_ = true;  // B is the running mean until the first epoch ends
  cv::Mat still_;            // CV_16UC1 frames since a held pixel was last in the motion mask
  cv::Mat left_;             // CV_16UC1 stamp of the last frame a pixel was vacated (0: never)
  uint16_t left_frame_ = 1;  // this frame's stamp (vacated_seen_leaving)
  cv::Mat evidence_;         // CV_32FC1 running mean of (I − B)² / σ² of held pixels
  // The shape test's images (and components_' buffers): allocated only when the test is on.
  cv::Mat seeds_;  // CV_8UC1 stream-like components of union_ holding motion
  cv::Mat union_;  // CV_8UC1 motion ∪ recent motion ∪ held
  SeededComponents components_;
  double cumulative_gain_ = 1.0;
  double drift_x_ = 0, drift_y_ = 0;  // leaky sum of the global image shifts (camera_move_px)
  uint64_t camera_moves_ = 0;
  bool have_background_ = false;
  bool allocated_ = false;
  int held_count_ = 0;
};

}  // namespace stereoflow
